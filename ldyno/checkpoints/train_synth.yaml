# ldyno-vio train --config for the shipped checkpoint (ldyno/checkpoints/README.md); keys not named are defaults.
objective: consistency    # the per-cell consistency BCE alone (validation: pose+consistency got worse from epoch 1)
lr: 2.0e-4                # at 1e-3 the validation mask metric was best after the first epoch and then got worse
window_stride: 4          # every training pair once per epoch (window 5): more epochs in the same CPU time
consistency:
  label_gap: 8            # chosen on validation seed 200: label recall 0.49 vs 0.36 at gap 4, precision 0.74 both
