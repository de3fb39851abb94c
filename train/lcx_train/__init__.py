"""LCX trainer: MA-POCA (ML-Agents' algorithm) in PyTorch over the lcx_env bindings."""

import os

# torch's OpenMP threads (GNU libgomp) spin for a long time after each parallel region by default. On this 2-core
# machine they then take the CPU from the sim's threads during the rollout (the env ran at half speed) and from
# other processes. A short spin keeps back-to-back operators fast and yields soon after (docs/training.md
# section 12). It only takes effect if torch was not imported before this package; a value set by the user wins.
os.environ.setdefault("GOMP_SPINCOUNT", "10000")
