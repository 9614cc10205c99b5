"""Relation-aware GAT (Eq. 6-9) and guiding weights, against a per-node loop reference."""
from __future__ import annotations

import copy

import pytest
import torch
import torch.nn.functional as F

from core.graph import EDGE_INDEX, parse_many
from core.models.gat import GAT, GraphBatch, KIND_ACTION

TEXTS = ["a man walks forward, then squats to pick something up with both hands",
         "person waves", "the sky is blue", "a person jumps twice and turns around slowly"]


@pytest.fixture(scope="module")
def graphs():
    return parse_many(TEXTS)


def features(graphs, dim=16, seed=0):
    g = torch.Generator().manual_seed(seed)
    return [torch.randn(gr.num_nodes, dim, generator=g) for gr in graphs]


def model(in_dim=16, out_dim=16, seed=0, **kw):
    torch.manual_seed(seed)
    return GAT(in_dim, out_dim, **kw).eval()


def reference(gat: GAT, graph, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. 6-9 one node at a time: (output (n, out), attention (n, n))."""
    n = x.shape[0]
    types = {}
    for e in graph.edges:
        types[(e.src, e.dst)] = types[(e.dst, e.src)] = EDGE_INDEX[e.type]
    wh = x @ gat.W.weight.T
    alpha = torch.zeros(n, n)
    out = torch.zeros(n, gat.out_dim)
    for i in range(n):
        neigh = [i] + [j for j in range(n) if (i, j) in types]
        scores = []
        for j in neigh:
            s = gat.M[0] @ wh[i] + gat.M[1] @ wh[j]
            if j != i:
                r = types[(i, j)]
                s = s + gat.relation_weight * (gat.M_rel[r, 0] @ wh[i] + gat.M_rel[r, 1] @ wh[j])
            scores.append(F.leaky_relu(s, 0.2))
        a = torch.softmax(torch.stack(scores), 0)
        for a_j, j in zip(a, neigh):
            alpha[i, j] = a_j
        out[i] = F.elu(sum(a_j * wh[j] for a_j, j in zip(a, neigh))) + x[i]
    return out, alpha


def test_batch_layout(graphs):
    b = GraphBatch.from_graphs(graphs, features(graphs))
    n = max(g.num_nodes for g in graphs)
    assert b.x.shape == (4, n, 16)
    assert b.edge_type.shape == (4, n, n) and b.edge_type.dtype == torch.long
    assert torch.equal(b.edge_type, b.edge_type.transpose(1, 2))   # undirected
    assert b.node_kind[0, 0] == 0 and (b.node_kind[2, 1:] == -1).all()
    assert torch.equal(b.mask, b.node_kind >= 0)
    assert b.n_actions.tolist() == [len(g.actions) for g in graphs]
    g0 = graphs[0]
    assert b.edge_type[0, 0, 1] == EDGE_INDEX["MA"]
    spec = 1 + len(g0.actions)
    assert b.edge_type[0, 1, spec] == EDGE_INDEX[g0.actions[0].specifics[0].role]
    assert (b.edge_type[0, g0.num_nodes:] == -1).all()


def test_matches_the_loop_reference(graphs):
    gat = model()
    feats = features(graphs)
    b = GraphBatch.from_graphs(graphs, feats)
    with torch.no_grad():
        out = gat(b)
        alpha = gat.attention(b)
        for i, (g, x) in enumerate(zip(graphs, feats)):
            ref_out, ref_alpha = reference(gat, g, x)
            n = g.num_nodes
            assert torch.allclose(out[i, :n], ref_out, atol=1e-5)
            assert torch.allclose(alpha[i, :n, :n], ref_alpha, atol=1e-6)


def test_softmax_sums_to_one_over_real_neighbours(graphs):
    b = GraphBatch.from_graphs(graphs, features(graphs))
    with torch.no_grad():
        alpha = model().attention(b)
    sums = alpha.sum(-1)
    assert torch.allclose(sums[b.mask], torch.ones(int(b.mask.sum())), atol=1e-6)
    assert (sums[~b.mask] == 0).all()
    neigh = (b.edge_type >= 0) | torch.eye(b.x.shape[1], dtype=torch.bool)
    assert (alpha[~neigh] == 0).all()   # nothing leaks to non-neighbours or padding
    assert torch.isfinite(alpha).all()


def test_padding_does_not_change_results(graphs):
    gat = model()
    feats = features(graphs)
    small = graphs[1]   # "person waves": 3 nodes, padded to the paper example's size in the batch
    with torch.no_grad():
        alone = GraphBatch.from_graphs([small], [feats[1]])
        batch = GraphBatch.from_graphs(graphs, feats)
        n = small.num_nodes
        assert torch.allclose(gat(alone)[0, :n], gat(batch)[1, :n], atol=1e-6)
        w_alone = gat.guiding_weights(alone)[0]
        w_batch = gat.guiding_weights(batch)[1]
        assert torch.allclose(w_alone, w_batch[: w_alone.shape[0]], atol=1e-7)
        assert (w_batch[w_alone.shape[0]:] == 0).all()
        assert (gat(batch)[~batch.mask] == 0).all()


def test_relation_term_is_added_with_weight_001(graphs):
    g = graphs[1]
    x = features([g])[0]
    b = GraphBatch.from_graphs([g], [x])
    gat = model()
    with torch.no_grad():
        gat.M_rel.zero_()
        _, base, _ = gat.scores(b)
        # a relation vector only for MA edges: only the motion<->action scores move, by 0.01 * M_r.[Wh_i||Wh_j]
        gat.M_rel[EDGE_INDEX["MA"], 0] = 1.0
        _, with_rel, neigh = gat.scores(b)
        wh = gat.W(x)
        shared = gat.M[0] @ wh[0] + gat.M[1] @ wh[1]
        expected = F.leaky_relu(shared + 0.01 * wh[0].sum(), 0.2)
        assert torch.allclose(with_rel[0, 0, 1], expected, atol=1e-6)
        changed = (with_rel != base) & neigh[0]
        ma = b.edge_type[0] == EDGE_INDEX["MA"]
        assert not (changed[0] & ~ma).any()
        assert changed[0][ma].any()
        # with weight 0 the relation vectors do not matter
        gat.relation_weight = 0.0
        _, no_rel, _ = gat.scores(b)
        assert torch.equal(no_rel, base)


def test_edge_type_changes_attention(graphs):
    g = graphs[3]
    x = features([g])[0]
    gat = model()
    b = GraphBatch.from_graphs([g], [x])
    b2 = GraphBatch(b.x, b.edge_type.clone(), b.node_kind, b.mask)
    # relabel the first action's specifics as OTHERS: the scores on those edges change
    first_spec = 1 + len(g.actions)
    b2.edge_type[0, 1, first_spec] = b2.edge_type[0, first_spec, 1] = EDGE_INDEX["OTHERS"]
    with torch.no_grad():
        a1, a2 = gat.attention(b), gat.attention(b2)
    assert not torch.allclose(a1[0, 1], a2[0, 1])
    assert torch.allclose(a1[0, 0], a2[0, 0])   # the motion node's neighbourhood is untouched


def test_skip_connection(graphs):
    feats = features(graphs)
    b = GraphBatch.from_graphs(graphs, feats)
    with torch.no_grad():
        with_skip = model(skip=True)(b)
        without = model(skip=False)(b)
        assert torch.allclose(with_skip - without, b.x * b.mask[..., None], atol=1e-6)
        # widths differ: the skip goes through a learned projection
        proj = model(16, 8, skip=True)
        plain = copy.deepcopy(proj)
        plain.skip = None
        diff = proj(b) - plain(b)
        assert torch.allclose(diff, proj.skip(b.x) * b.mask[..., None], atol=1e-6)


def test_guiding_weights(graphs):
    b = GraphBatch.from_graphs(graphs, features(graphs))
    gat = model()
    with torch.no_grad():
        w = gat.guiding_weights(b)
        alpha = gat.attention(b)
    k = b.n_actions.tolist()
    assert w.shape == (4, max(k))
    assert ((w >= 0) & (w <= 1)).all()
    for i, ki in enumerate(k):
        assert torch.allclose(w[i, :ki], alpha[i, 0, 1:1 + ki])
        assert (w[i, ki:] == 0).all()
        # the actions share the motion node's attention with its self-loop
        assert float(w[i].sum()) < 1.0
        if ki:
            assert float(w[i].sum() + alpha[i, 0, 0]) == pytest.approx(1.0, abs=1e-6)
    assert (w[2] == 0).all()   # no actions at all
    assert (b.node_kind[:, 1:1 + max(k)] == KIND_ACTION).sum() == sum(k)


def test_deterministic_in_eval_and_dropout_in_training(graphs):
    b = GraphBatch.from_graphs(graphs, features(graphs))
    gat = model(dropout=0.5)
    with torch.no_grad():
        assert torch.equal(gat(b), gat(b))
        assert torch.equal(gat(b), model(dropout=0.5)(b))   # same seed, same weights, same output
        gat.train()
        torch.manual_seed(1)
        assert not torch.allclose(gat(b), gat.eval()(b))


def test_gradients_reach_every_parameter(graphs):
    b = GraphBatch.from_graphs(graphs, features(graphs))
    gat = model(16, 8).train()
    loss = gat(b).pow(2).sum() + gat.guiding_weights(b).sum()
    loss.backward()
    for name, p in gat.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name


def test_bad_batches(graphs):
    with pytest.raises(ValueError, match="do not match the graph"):
        GraphBatch.from_graphs(graphs[:1], [torch.zeros(2, 16)])
    with pytest.raises(ValueError, match="2 graphs but 1"):
        GraphBatch.from_graphs(graphs[:2], features(graphs[:1]))
    with pytest.raises(ValueError, match="at least one graph"):
        GraphBatch.from_graphs([], [])


def test_word_drop_only_in_training(graphs):
    """Word dropout empties some nodes' bags in training (as an unseen verb does at inference) and
    leaves evaluation exactly as without it."""
    b = GraphBatch.from_graphs(graphs, features(graphs))
    vocab = ["walk", "forward", "squat", "pick", "hand", "wave", "jump", "twice", "turn", "slowly"]
    plain = model(16, 16, vocabulary=vocab, dropout=0.0)
    dropped = model(16, 16, vocabulary=vocab, dropout=0.0, word_drop=0.5)
    with torch.no_grad():
        for p in plain.words.parameters():
            p.normal_()                                  # the init is near zero: make the bag visible
        dropped.load_state_dict(plain.state_dict())
        assert torch.equal(dropped(b), plain(b))         # eval: no drop
        dropped.train(), plain.train()
        assert torch.equal(plain(b), plain.eval()(b))    # word_drop 0 (and no dropout): train == eval
        torch.manual_seed(3)
        a = dropped.train()(b)
        torch.manual_seed(3)
        assert torch.equal(a, dropped(b))                # seeded: the same words drop
        assert not torch.allclose(a, plain(b))
        bag = dropped.words
        ids = bag.ids(b.texts, b.x.shape[1])
        torch.manual_seed(0)
        kept = (bag.train()(ids) - bag.eval()(ids)).abs().sum(-1) == 0
        assert kept.any() and not kept[(ids > 0).any(-1)].all()   # some bags changed, not all
    with pytest.raises(ValueError, match="word_drop"):
        GAT(16, 16, vocabulary=vocab, word_drop=1.0)


def test_verb_drop_removes_a_verb_from_every_node(graphs):
    """verb_drop makes an action's verb unknown in its action node and in the motion node at once
    (as an unseen verb is at inference), leaves other words alone, and is off in evaluation."""
    from core.models.words import drop_verbs
    b = GraphBatch.from_graphs(graphs, features(graphs))
    vocab = ["walk", "forward", "squat", "pick", "hand", "wave", "jump", "twice", "turn", "slowly"]
    gat = model(16, 16, vocabulary=vocab, dropout=0.0, verb_drop=0.5)
    bag = gat.words
    ids = bag.ids(b.texts, b.x.shape[1])
    is_action = b.node_kind == KIND_ACTION
    walk, hand = bag.index["walk"], bag.index["hand"]
    assert (ids[0, 0] == walk).any() and (ids[0, 0] == hand).any()   # the motion node holds both
    always = drop_verbs(ids, is_action, 0.999999)
    never = drop_verbs(ids, is_action, 0.0)
    assert torch.equal(never, ids)
    verbs = set(ids[is_action].flatten().tolist()) - {0}
    assert walk in verbs and hand not in verbs
    for v in verbs:
        assert not (always == v).any()                  # gone from every node, motion node included
    assert (always[0, 0] == hand).any()                 # a non-verb word stays
    # p = 0.5: some verbs drop, not all
    torch.manual_seed(0)
    some = drop_verbs(ids, is_action, 0.5)
    assert not torch.equal(some, ids) and not torch.equal(some, always)
    with torch.no_grad():
        for p in bag.parameters():
            p.normal_()
    out_eval = gat.eval()(b)
    assert torch.equal(out_eval, gat.eval()(b))
    torch.manual_seed(1)
    assert not torch.allclose(gat.train()(b), out_eval)
    with pytest.raises(ValueError, match="verb_drop"):
        GAT(16, 16, vocabulary=vocab, verb_drop=1.0)
