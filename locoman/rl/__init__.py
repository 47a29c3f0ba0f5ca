"""The built-in D4PG (paper Algorithm 1): learner, K actors, replay with priorities, checkpoints.

- `learner`: the update step (categorical projection, critic and actor losses, target update).
- `networks`: MLP for vector observations, the paper's Fig. 4 for depth images.
- `replay`: N-step transitions, sum tree, uniform / td / fsm sampling.
- `actor`: exploring actors (processes) and deterministic evaluation.
- `train`: a whole run (rate limiting, restarts, evaluation, checkpoints, resume).
- `checkpoint`, `metrics`, `policy` (`load_policy(RUN_DIR)(obs) -> action`).

Importing this package imports nothing heavy; its modules import torch.
"""
