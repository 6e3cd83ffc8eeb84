# ldyno-vio train --config for the shipped checkpoint (ldyno/checkpoints/README.md); keys not named are defaults.
# Every key below is also TrainConfig's default (since the session-31 checkpoint): the file records the recipe
# explicitly, and the command without --config runs with the same config, key for key (tests/unit/test_training.py).
objective: consistency    # the per-cell consistency BCE alone (validation: pose+consistency and pose got worse)
lr: 1.0e-4                # at 1e-3 the validation mask metric was best after the first epoch and then got worse; at
                          #   2e-4 it swung from epoch to epoch (sessions 23-30); 1e-4 improved for four in a row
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
  inconsistent_weight: 8.0  # an inconsistent cell's evidence counts 8x (4 before the session-31 checkpoint; with
                          #   4 and lr 1e-4 the later epochs bought static recall with moving keypoints, dynamic kp
                          #   ratio vs random 0.431; with 8, 0.361 on the same validation seeds)
  unlabelled_target: 0.25 # cells without matches rank below static textured ones (0.5: the mask kept textureless
                          #   cells; validation informedness 0.373 at 0.25 vs 0.287 at 0.5)
val_neighbour_min: 0.5    # the epoch is picked with run's 3x3 neighbourhood rule (run's attention_neighbour_min)
model:                    # twice the default input resolution, the same 15×24 cell grid and about the same cost
  input_width: 384
  input_height: 240
  stride: 16              # 2 ** (stages + 1) with the three encoder stages below
  encoder_channels: [8, 16, 32]
