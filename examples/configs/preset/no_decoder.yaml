# @package _global_
# The paper's "Dreamer without decoder" ablation: R2-Dreamer with the Barlow Twins weight at 0,
# i.e. no visual representation loss at all (rep_loss none: no projector is built). Paper
# hyperparameters otherwise; add device=cuda for a full-size run.
model:
  rep_loss: none
