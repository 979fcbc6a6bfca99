"""Array-namespace helpers shared by the xp-generic core."""


def clip(xp, x, lo, hi):
    """xp.clip(x, lo, hi) without numpy's Python-level wrapper (about 4 us a call,
    called thousands of times a trial); the same values, NaN included."""
    return xp.minimum(xp.maximum(x, lo), hi)
