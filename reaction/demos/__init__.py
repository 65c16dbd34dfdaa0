"""Demonstration datasets: sharded state-action trajectories of both partners (``dataset``)."""

from reaction.demos.dataset import DemoDataError, DemoDataset, DemoItem, DemoWriter, item_key

__all__ = ["DemoDataError", "DemoDataset", "DemoItem", "DemoWriter", "item_key"]
