"""Data splits of the synthetic generator's seeds (one place; README and checkpoint README print them).

- ``TRAIN_SEEDS``: sequences a checkpoint may be trained on.
- ``VALIDATION_SEEDS``: sequences for choices (epoch, smoothing, objective, thresholds).
- ``TEST_SEEDS``: sequences for the reported figures only; nothing is chosen on them.
  Replays of real flights (``ldyno-vio synth --replay``) follow their seed: one with a training or validation seed
  is training or validation data (the same flight, another room draw and other moving objects); any other seed
  — the default 0 included — makes it test data.
"""

TRAIN_SEEDS = range(100, 200)
VALIDATION_SEEDS = range(200, 300)
TEST_SEEDS = range(300, 400)
DEFAULT_TEST_SEEDS = (300, 301, 302, 303, 304)
DEFAULT_VALIDATION_SEEDS = (200, 201, 202)
