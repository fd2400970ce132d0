"""Workflow verbs (single-factor, steepest, ccd, verify, report) registered on the CLI app."""


def register(app) -> None:
    pass
