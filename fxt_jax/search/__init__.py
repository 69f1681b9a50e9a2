"""Searching for the worst case: the falsifier and the region-of-attraction search."""
