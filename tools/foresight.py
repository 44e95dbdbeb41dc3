"""`skylane diagnose foresight` under the name the committed reports cite (skylane.paper.diagnostics.foresight)."""

from skylane.paper.diagnostics.foresight import main

main()
