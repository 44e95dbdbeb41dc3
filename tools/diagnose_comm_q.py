"""`skylane diagnose comm-q` under the name the committed reports cite (skylane.paper.diagnostics.comm_q)."""

from skylane.paper.diagnostics.comm_q import main

main()
