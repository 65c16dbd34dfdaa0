"""Reactor learning: state features of both humans (``states``), the VAEs, forward dynamics model
and reactor policy (``models``), and the contrastive losses (``losses``)."""
