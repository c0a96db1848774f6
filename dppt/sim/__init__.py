"""Simulated PR2 worlds, arm, camera and tasks (SPEC §2-§4)."""
