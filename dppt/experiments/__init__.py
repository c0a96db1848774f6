"""Experiment protocols of the paper: each turns trained layers into tidy results (SPEC §8)."""
