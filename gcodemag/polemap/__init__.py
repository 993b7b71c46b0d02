"""Pole maps: TOML regions -> target polarity (N, S, off) anywhere on the bed."""

from .load import load_pole_map, parse_pole_map, resolve_map
from .model import Domain, PoleMap, Region, Stripes

__all__ = ["load_pole_map", "parse_pole_map", "resolve_map", "PoleMap", "Region", "Stripes", "Domain"]
