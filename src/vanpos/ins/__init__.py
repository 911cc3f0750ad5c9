"""Inertial navigation: the compiled strapdown mechanization and the coarse alignment (levelling, heading);
the fine alignment is a filter run (:mod:`vanpos.filter.alignment`)."""

from vanpos.ins.strapdown import mechanize

__all__ = ["mechanize"]
