"""Stages of the workflow, one module per CLI verb: run (one simulation), screening, steepest, ccd, verify, report."""
