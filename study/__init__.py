"""Layer 3: data sets, the study runner, reports, the viewer and the command line."""
