"""argparse types shared by the subcommands (``register``, ``build-model``, ``import-model``)."""

import argparse


def positive_count(text):
    """An argparse type: an integer of at least 1."""
    value = int(text) if text.strip().isdigit() else 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number of at least 1, got {text!r}")
    return value
