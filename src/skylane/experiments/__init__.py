"""skylane's experiment engine: sweeps on one machine or a Ray cluster, their results and statistics.

Data flows one way: a grid of cells (:mod:`.grid`) -> an executor runs each cell's train-then-evaluate
(:mod:`.executors`, :mod:`.runner`) -> the results folder (:mod:`.store`, resumable, atomic) -> tidy tables
(:mod:`.results`) -> across-seed statistics (:mod:`.stats`); :mod:`.archive` keeps a committed study's cells
restorable from git history. The paper's reproduction and the ablation study are built on it in skylane.paper;
the ``skylane sweep`` command that drives it is skylane.cli's. Nothing heavy (torch, matplotlib, ray) is imported
here.
"""
