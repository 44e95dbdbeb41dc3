"""skylane's experiment machinery: sweeps on one machine or a Ray cluster, statistics, figures and the claims table.

Data flows one way: a grid of cells (:mod:`.grid`) -> an executor runs each cell's train-then-evaluate
(:mod:`.executors`, :mod:`.runner`) -> the results folder (:mod:`.store`, resumable, atomic) -> tidy tables
(:mod:`.results`) -> across-seed statistics (:mod:`.stats`) -> figures (:mod:`.figures`) and ``REPORT.md``
(:mod:`.report`). :mod:`.reproduce` defines the paper's Figs. 3-5 on top of it (their panels: :mod:`.panels`); the
``skylane sweep``, ``reproduce`` and ``study`` commands that drive it are skylane.cli's. Nothing heavy (torch,
matplotlib, ray) is imported here.
"""
