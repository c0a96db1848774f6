"""Pictures of the task scenes for the README and reports (``dppt render-scenes``)."""

from __future__ import annotations

from pathlib import Path

import mujoco

from dppt.io import atomic_write
from dppt.sim.camera import crop_resize
from dppt.sim.tasks import TASKS, make_task


def render_scenes(out_dir: str | Path, seed: int = 1, width: int = 480,
                  height: int = 300) -> list[Path]:
    """One PNG per task: the side view beside what the overhead camera sees (with distractors)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for name in TASKS:
        task = make_task(name, "robot" if name != "reach" else "sim")
        scene = task.make_scene(seed, "none" if name == "reach" else "known")
        task.observe(scene)
        renderer = mujoco.Renderer(task.model, height, width)
        renderer.update_scene(task._data, camera="side")
        side = renderer.render()
        renderer.close()
        fig, axes = plt.subplots(1, 2, figsize=(7.2, 2.9), width_ratios=[1.6, 1])
        axes[0].imshow(side)
        axes[0].set_title(f"{name}: side view ({task.world.name} world)", fontsize=9)
        axes[1].imshow(crop_resize(task._camera.render(task._data)))
        axes[1].set_title("overhead camera, 200x200 (before centring)", fontsize=9)
        for ax in axes:
            ax.axis("off")
        fig.tight_layout()
        path = Path(out_dir) / f"scene_{name}.png"
        atomic_write(path, lambda p, fig=fig: fig.savefig(p, dpi=80, format="png"))
        plt.close(fig)
        task.close()
        paths.append(path)
    return paths


__all__ = ["render_scenes"]
