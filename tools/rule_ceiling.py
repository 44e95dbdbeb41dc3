"""`skylane diagnose rule-ceiling` under the name the committed reports cite (skylane.paper.diagnostics.rule_ceiling)."""

from skylane.paper.diagnostics.rule_ceiling import main

main()
