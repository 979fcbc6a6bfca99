"""Array-namespace helpers shared by the xp-generic core."""


def clip(xp, x, lo, hi):
    """xp.clip(x, lo, hi) without numpy's Python-level wrapper (about 4 us a call,
    called thousands of times a trial); the same values, NaN included."""
    return xp.minimum(xp.maximum(x, lo), hi)


# --- Python-float twins of numpy's scalar maximum / minimum / clip (CPU fast paths) -----------
# numpy's maximum(a, b) on scalars returns b on a tie (so maximum(0.0, -0.0) is -0.0) and NaN
# when either is NaN; these return the same float, bit for bit, without a ufunc call (about
# 1 us each on Python floats). For numpy-only fast paths that must equal the xp code exactly.
def fmax(a, b):
    return a if (a > b or a != a) else b


def fmin(a, b):
    return a if (a < b or a != a) else b


def fclip(x, lo, hi):
    """clip(np, x, lo, hi) on Python floats, the same bits (lo, hi not NaN)."""
    x = x if (x > lo or x != x) else lo
    return x if (x < hi or x != x) else hi
