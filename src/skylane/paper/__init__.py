"""What serves the paper and the study, on top of the engine (skylane.experiments): the reproduction of Figs. 3-5
(:mod:`.reproduce`, its panels: :mod:`.panels`), its REPORT.md with the paper's seven claims and their verdicts
(:mod:`.report`) and what the model allows for each (:mod:`.feasibility`), the figures (:mod:`.figures`), the
ablation study (:mod:`.study`, its variants in ``variants.toml``) and its diagnostics (:mod:`.diagnostics`). The
``skylane reproduce``, ``study`` and ``diagnose`` commands that drive it are skylane.cli's. Nothing heavy
(torch, matplotlib, ray) is imported here.
"""
