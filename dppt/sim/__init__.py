"""Simulated PR2 worlds, arm, camera and tasks (docs/design.md §2-§4)."""
