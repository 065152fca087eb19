"""The route model (docs/model.md §1–§2): scenarios and their files, the one batched cost model, the exact guard
search of a step, replay and simulation of plans, and the observation encodings.

Everything else in covermove — solvers, environments, learners, figures — is built on these modules; a second
domain (teams on graphs) will sit beside this package with a model of its own.
"""
