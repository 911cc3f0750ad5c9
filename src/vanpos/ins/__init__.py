"""Inertial navigation: the compiled strapdown mechanization and the coarse alignment (levelling, heading);
the fine alignment is a filter run (:mod:`vanpos.filter.alignment`)."""

__all__ = ["mechanize"]


def __getattr__(name):
    if name == "mechanize":  # its module loads numba (~0.3 s): imported on first use, not by the alignment's helpers
        from vanpos.ins.strapdown import mechanize

        return mechanize
    raise AttributeError(f"module 'vanpos.ins' has no attribute {name!r}")
