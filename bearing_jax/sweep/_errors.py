"""The sweep store's error and warning."""


class SweepStoreError(ValueError):
    """A sweep store that does not match the sweep asked for, is written by another sweep, or
    is incomplete or damaged."""


class SweepStoreWarning(UserWarning):
    """Something a resume repaired: a damaged chunk computed again, a stale lock taken over."""
