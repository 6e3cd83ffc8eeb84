# ldyno-vio train --config for the shipped checkpoint (ldyno/checkpoints/README.md); keys not named are defaults.
# Since session 25 every key below but val_neighbour_min is also TrainConfig's default: the file records the recipe
# explicitly.
val_neighbour_min: 0.0    # the epoch was picked without run's neighbourhood rule (added in session 28, default 0.5
                          #   since; with it the same run's best epoch is another: checkpoint README)
objective: consistency    # the per-cell consistency BCE alone (validation: pose+consistency and pose got worse)
lr: 2.0e-4                # at 1e-3 the validation mask metric was best after the first epoch and then got worse
lr_schedule: cosine       # from lr down to lr · lr_min_ratio (0.1) over the run's epochs
window_stride: 4          # every training pair once per epoch (window 5): more epochs in the same CPU time
augment:
  hflip: 0.5              # half the windows mirrored left-right (frames, cell labels and pose targets)
consistency:
  label_gaps: [8]         # chosen on validation seed 200: label recall 0.49 vs 0.36 at gap 4, precision 0.74 both
  inconsistent_cell_count: 2  # a cell with >= 2 inconsistent matches is labelled inconsistent outright (target 0),
                          #   so moving objects rank below textureless cells (validation informedness 0.514 vs 0.482
                          #   without, same proxies; vo bench seeds 200-209, dynamic kp ratio vs random: 0.425 vs
                          #   0.480 for the session-20 checkpoint)
  unlabelled_target: 0.25 # cells without matches rank below static textured ones (0.5: the mask kept textureless
                          #   cells; validation informedness 0.373 at 0.25 vs 0.287 at 0.5)
model:                    # twice the default input resolution, the same 15×24 cell grid and about the same cost
  input_width: 384
  input_height: 240
  stride: 16              # 2 ** (stages + 1) with the three encoder stages below
  encoder_channels: [8, 16, 32]
