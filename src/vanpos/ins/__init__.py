"""Inertial navigation: the compiled strapdown mechanization (alignment comes with the filter)."""

from vanpos.ins.strapdown import mechanize

__all__ = ["mechanize"]
