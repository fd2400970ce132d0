"""The paper's workflow stages below the CLI: run (one simulation), screening, steepest, ccd, verify, report, and
their figures and tables."""
