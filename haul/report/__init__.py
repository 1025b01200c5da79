"""Report pages: ``report.html`` per run (:mod:`haul.report.run_page`) and per sweep (:mod:`haul.report.sweep_page`)."""
