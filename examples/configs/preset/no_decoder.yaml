# @package _global_
# The paper's "Dreamer without decoder" ablation: R2-Dreamer without the Barlow Twins term, i.e. no
# visual representation loss at all (method none: the shared world-model terms alone, no projector).
# Paper hyperparameters otherwise; add device=cuda for a full-size run.
defaults:
  - override /model/method: none
