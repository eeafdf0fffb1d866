"""Shipped campaign files (``coopmanip sweep --list``)."""
