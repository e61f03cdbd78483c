"""Built-in scenes and scene loading: a built-in name or a ``.toml`` path, then the resolution preset
(``[presets.<name>]``, ``auto`` picking ``seed`` on a GPU and ``coarse`` or ``ci`` on a CPU), then the
``--set`` overrides, deep-merged in that order and validated once (:func:`warp_sphdem.scene.config.from_dict`)."""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from warp_sphdem.scene.config import SceneError, deep_merge, from_dict, load_toml, parse_override
from warp_sphdem.scene.schema import Scene

__all__ = ["LoadedScene", "builtin_scene_names", "builtin_scene_path", "load_scene", "pick_preset"]

PRESET_ORDER = ("ci", "coarse", "seed")


@dataclass
class LoadedScene:
    scene: Scene
    source: str
    presets: dict  # name -> override table, as in the file
    resolved: dict  # the merged table that was validated (without presets)


# a source checkout imported without installing (PYTHONPATH=checkout): scenes/ beside the package
SOURCE_SCENE_DIR = Path(__file__).resolve().parents[2] / "scenes"


def _scene_dir() -> Path:
    try:
        return Path(str(resources.files("warp_sphdem.scene_files")))
    except ModuleNotFoundError:
        return SOURCE_SCENE_DIR


def builtin_scene_names() -> list[str]:
    return sorted(p.stem for p in _scene_dir().glob("*.toml"))


def builtin_scene_path(name: str) -> Path:
    return _scene_dir() / f"{name}.toml"


def _resolve_source(name_or_path: str) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists() or "/" in name_or_path:
        if not p.exists():
            raise SceneError(f"{name_or_path}: file not found")
        return p
    names = builtin_scene_names()
    if name_or_path not in names:
        import difflib

        hint = difflib.get_close_matches(name_or_path, names, n=1)
        dym = f" (did you mean '{hint[0]}'?)" if hint else ""
        raise SceneError(f"scene: '{name_or_path}' is not a built-in scene or a file{dym}; built-in: {', '.join(names)}")
    return builtin_scene_path(name_or_path)


def pick_preset(presets: dict, requested: str, *, gpu: bool) -> str:
    """``auto`` takes ``seed`` on a GPU and ``coarse`` (else ``ci``) on a CPU; '' when the file has none."""
    if requested != "auto":
        return requested
    order = ("seed", "coarse", "ci") if gpu else ("coarse", "ci")
    for name in order:
        if name in presets:
            return name
    return ""


def load_scene(name_or_path: str, *, resolution: str = "auto", overrides: list[str] = (), gpu: bool = False,
               end_time: float | None = None) -> LoadedScene:
    path = _resolve_source(name_or_path)
    src = str(path) if Path(name_or_path).exists() or "/" in name_or_path else f"{path.stem}.toml"
    raw = load_toml(path)
    presets = raw.pop("presets", {})
    if not isinstance(presets, dict) or any(not isinstance(v, dict) for v in presets.values()):
        raise SceneError(f"{src}: presets: expected tables [presets.<name>]")
    preset = pick_preset(presets, resolution, gpu=gpu)
    data = raw
    if preset:
        if preset not in presets:
            have = ", ".join(presets) or "none"
            raise SceneError(f"--resolution: '{preset}' is not a preset of {src}; allowed: auto, {have}")
        data = deep_merge(data, presets[preset])
    for text in overrides:
        data = deep_merge(data, parse_override(text))
    if end_time is not None:
        data = deep_merge(data, {"time": {"end": end_time}})
    if preset:
        data = deep_merge(data, {"preset": preset})
    scene = from_dict(Scene, data, src=src if not overrides else f"{src} (with --set)")
    if not scene.scene.name or scene.scene.name == "unnamed":
        scene.scene.name = path.stem
    return LoadedScene(scene=scene, source=str(path), presets=presets, resolved=data)
