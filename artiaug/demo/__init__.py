"""Procedural articulated objects in PartNet-Mobility layout, for running artiaug without the dataset."""

from artiaug.demo.shapes import DEMO_CATEGORIES, make_demo_asset

__all__ = ["DEMO_CATEGORIES", "make_demo_asset"]
