"""LCX trainer: MA-POCA (ML-Agents' algorithm) in PyTorch over the lcx_env bindings."""
