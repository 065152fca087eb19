"""Environments: Gymnasium (single and native vector) and PettingZoo (parallel)."""
