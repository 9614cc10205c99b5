"""core.eval: the paper's metrics, our evaluator, and the evaluation table.

- `metrics`: R-Precision, FID, MM-Dist, Diversity, MModality, 95% CI (T2M's definitions).
- `footskate`: share of frames with a sliding contact foot.
- `controllability`: Spearman(λ_k, distance to local action k) over a λ sweep.
- `evaluator` / `train_evaluator`: the text-motion feature space and its contrastive training.
- `testset`, `benchmark`, `table`: the clips, the rows of `python -m core.eval`, their markdown.
- `calibrate`: local-action guidance settings measured on the action level (`python -m core.eval.calibrate`).
"""
