"""Experiment protocols of the paper: each turns trained layers into tidy results (design.md §8)."""
