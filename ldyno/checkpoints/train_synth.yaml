# ldyno-vio train --config for the shipped checkpoint (ldyno/checkpoints/README.md); keys not named are defaults.
objective: consistency    # the per-cell consistency BCE alone (validation: pose+consistency and pose got worse)
lr: 2.0e-4                # at 1e-3 the validation mask metric was best after the first epoch and then got worse
lr_schedule: cosine       # from lr down to lr · lr_min_ratio (0.1) over the run's epochs
window_stride: 4          # every training pair once per epoch (window 5): more epochs in the same CPU time
consistency:
  label_gaps: [8]         # chosen on validation seed 200: label recall 0.49 vs 0.36 at gap 4, precision 0.74 both
  unlabelled_target: 0.25 # cells without matches rank below static textured ones (0.5: the mask kept textureless
                          #   cells; validation informedness 0.373 at 0.25 vs 0.287 at 0.5)
val_smoothing: 0.9        # the epoch of the shipped weights was picked with run's former rule (EMA 0.9, no minimum);
val_min_frames: 1         #   kept here so this command selects as it did. New training runs default to run's rule
