"""TextEncoder: span pooling through offsets, batching, cache, offline loading, CLIP option."""
from __future__ import annotations

import json
import socket
import string

import pytest
import torch

from core.graph import parse, parse_many
from core.text import TextEncoder
from core.text.pooling import tokens_in_span

PAPER = ("a man walks forward, then squats to pick something up with both hands, "
         "stands back up, and resumes walking")


@pytest.fixture(scope="module")
def encoder():
    # Any socket connection fails while the model loads: the encoder must never need the network.
    real_connect = socket.socket.connect

    def refuse(self, *a, **k):
        raise OSError("network disabled in this test")

    socket.socket.connect = refuse
    try:
        return TextEncoder("minilm")
    finally:
        socket.socket.connect = real_connect


def _states(enc, text):
    tok = enc.backend.tokenizer
    batch = tok([text], return_offsets_mapping=True, return_tensors="pt")
    offsets = batch.pop("offset_mapping")[0]
    with torch.inference_mode():
        states = enc.backend.model(**batch).last_hidden_state[0]
    return tok.convert_ids_to_tokens(batch["input_ids"][0]), offsets, states


def test_dims_and_shapes(encoder):
    g = parse(PAPER)
    f = encoder.encode(g)
    assert encoder.dim == 384
    assert f.motion.shape == (384,)
    assert f.actions.shape == (len(g.actions), 384)
    assert f.specifics.shape == (len(g.specifics), 384)
    assert f.stacked().shape == (g.num_nodes, 384)
    assert f.motion.dtype == torch.float32


def test_span_pooling_picks_the_words_tokens(encoder):
    text = "a person walks forward with both hands"
    g = parse(text)
    tokens, offsets, states = _states(encoder, text)
    f = encoder.encode(g)
    # the action node is the state of the token "walks" alone
    i_walks = tokens.index("walks")
    assert torch.allclose(f.actions[0], states[i_walks], atol=1e-5)
    # the specific "with both hands" is the mean of exactly its three tokens
    k = [s.text for s in g.specifics].index("with both hands")
    idx = [tokens.index(w) for w in ("with", "both", "hands")]
    assert torch.allclose(f.specifics[k], states[idx].mean(0), atol=1e-5)
    assert not torch.allclose(f.specifics[k], states[idx[:2]].mean(0), atol=1e-3)
    # the motion node is the mean of all tokens (sentence-transformers pooling), [CLS] and [SEP] included
    assert torch.allclose(f.motion, states.mean(0), atol=1e-5)


def test_tokens_in_span_ignores_special_tokens():
    offsets = torch.tensor([[0, 0], [0, 1], [2, 8], [9, 14], [0, 0]])
    assert tokens_in_span(offsets, (2, 8)).tolist() == [False, False, True, False, False]
    assert tokens_in_span(offsets, (0, 14)).tolist() == [False, True, True, True, False]
    assert not tokens_in_span(offsets, (20, 25)).any()


def test_encode_many_matches_encode_and_is_deterministic(encoder):
    texts = [PAPER, "person jumps", "the sky is blue", "a person waves while walking slowly"]
    graphs = parse_many(texts)
    encoder.clear_cache()
    many = encoder.encode_many(graphs)
    encoder.clear_cache()
    for g, m in zip(graphs, many):
        one = encoder.encode(g)
        for a, b in ((one.motion, m.motion), (one.actions, m.actions), (one.specifics, m.specifics)):
            assert torch.allclose(a, b, atol=1e-5)   # padding inside a batch changes nothing


def test_cache_returns_the_same_features(encoder):
    g = parse("a person kicks with the left leg")
    a = encoder.encode(g)
    b = encoder.encode(parse("a person kicks with the left leg"))
    assert a is b
    encoder.clear_cache()
    c = encoder.encode(g)
    assert c is not a and torch.equal(c.motion, a.motion)


def test_cache_is_bounded(encoder):
    old_size = encoder.cache_size
    encoder.clear_cache()
    encoder.cache_size = 2
    try:
        graphs = parse_many(["a person jumps", "a person waves", "a person sits down"])
        encoder.encode_many(graphs[:1])
        encoder.encode_many(graphs[1:])
        assert len(encoder._cache) == 2
        assert [k[0] for k in encoder._cache] == ["a person waves", "a person sits down"]
    finally:
        encoder.cache_size = old_size


def test_zero_action_graph(encoder):
    f = encoder.encode(parse("the sky is blue"))
    assert f.actions.shape == (0, 384) and f.specifics.shape == (0, 384)


def test_encode_sentences(encoder):
    v = encoder.encode_sentences(["a person walks forward", "someone is walking forwards",
                                  "a man throws a ball"])
    assert v.shape == (3, 384)
    assert torch.allclose(v.norm(dim=-1), torch.ones(3), atol=1e-5)
    sim = v @ v.T
    assert sim[0, 1] > sim[0, 2]
    assert encoder.encode_sentences([]).shape == (0, 384)


def test_missing_clip_folder_says_what_to_do(tmp_path):
    with pytest.raises(FileNotFoundError, match="CLIP text encoder folder not found.*nothing is downloaded"):
        TextEncoder(f"clip:{tmp_path / 'no-such-clip'}")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="no config.json"):
        TextEncoder(f"clip:{tmp_path / 'empty'}")
    with pytest.raises(FileNotFoundError, match="text encoder folder not found"):
        TextEncoder(str(tmp_path / "nowhere"))
    with pytest.raises(ValueError, match="minilm"):
        TextEncoder("")


@pytest.fixture(scope="module")
def tiny_clip(tmp_path_factory):
    """A random-weight CLIP text model with a tiny BPE vocabulary, saved as a real local folder."""
    from transformers import CLIPTextConfig, CLIPTextModel, CLIPTokenizer

    d = tmp_path_factory.mktemp("clip")
    chars = list(string.ascii_lowercase) + list(".,!?'-")
    vocab = {c: i for i, c in enumerate(chars)}
    vocab.update({c + "</w>": len(chars) + i for i, c in enumerate(chars)})
    merges = ["#version: 0.2"]
    for a, b in [("w", "a"), ("wa", "l"), ("wal", "k"), ("walk", "s</w>")]:
        merges.append(f"{a} {b}")
        vocab[a + b] = len(vocab)
    vocab["<|startoftext|>"] = len(vocab)
    vocab["<|endoftext|>"] = len(vocab)
    (d / "vocab.json").write_text(json.dumps(vocab))
    (d / "merges.txt").write_text("\n".join(merges) + "\n")
    tok = CLIPTokenizer(str(d / "vocab.json"), str(d / "merges.txt"))
    torch.manual_seed(0)
    cfg = CLIPTextConfig(vocab_size=len(vocab), hidden_size=32, intermediate_size=64, num_hidden_layers=2,
                         num_attention_heads=2, max_position_embeddings=77,
                         bos_token_id=vocab["<|startoftext|>"], eos_token_id=vocab["<|endoftext|>"],
                         pad_token_id=vocab["<|endoftext|>"])
    CLIPTextModel(cfg).save_pretrained(str(d))
    tok.save_pretrained(str(d))
    return d


def test_clip_option_loads_a_local_folder_and_pools_eos(tiny_clip):
    enc = TextEncoder(f"clip:{tiny_clip}")
    assert enc.dim == 32
    text = "a person walks forward"
    g = parse(text)
    f = enc.encode(g)
    batch = enc.backend.tokenizer([text], return_tensors="pt")
    with torch.inference_mode():
        out = enc.backend.model(**batch)
    ids = batch["input_ids"][0].tolist()
    eos = ids.index(enc.backend.model.config.eos_token_id)
    # CLIP's motion node is its end-of-text token state (the pooled output)
    assert torch.allclose(f.motion, out.last_hidden_state[0, eos], atol=1e-5)
    assert torch.allclose(f.motion, out.pooler_output[0], atol=1e-5)
    toks = enc.backend.tokenizer.convert_ids_to_tokens(ids)
    assert torch.allclose(f.actions[0], out.last_hidden_state[0, toks.index("walks</w>")], atol=1e-5)
    assert enc.encode_sentences([text, "a person jumps"]).shape == (2, 32)
