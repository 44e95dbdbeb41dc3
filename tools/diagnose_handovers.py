"""`skylane diagnose handovers` under the name the committed reports cite (skylane.paper.diagnostics.handovers)."""

from skylane.paper.diagnostics.handovers import main

main()
