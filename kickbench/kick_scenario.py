"""Kick sections of a scenario ([[kick]] approaches, [placement]); filled in by the kick issue."""
from __future__ import annotations


def parse_kicks(root, data, path):
    return [], None
