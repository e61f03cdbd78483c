"""A run folder as the commands that work on a finished run read it (``render``, ``export-usd``): the
resolved scene the run wrote (``scene.toml``: presets and ``--set`` overrides already applied, so it is
read as it stands) and the frames (``frames.h5``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from warp_sphdem.scene.config import SceneError, from_dict, load_toml
from warp_sphdem.scene.schema import Scene

__all__ = ["RunFolder", "open_run", "read_scene"]


@dataclass
class RunFolder:
    path: Path
    scene: Scene
    frames: Path  # frames.h5


def read_scene(path) -> Scene:
    """The resolved scene a run wrote (validated again, as any scene)."""
    return from_dict(Scene, load_toml(Path(path)), src=str(path))


def open_run(run_dir, command: str) -> RunFolder:
    """The run in ``run_dir``; a SceneError naming ``command`` where it is not a run folder."""
    run = Path(run_dir)
    if not (run / "frames.h5").exists() or not (run / "scene.toml").exists():
        raise SceneError(f"{command}: {run} has no frames.h5 and scene.toml (not a run folder)")
    return RunFolder(path=run, scene=read_scene(run / "scene.toml"), frames=run / "frames.h5")
