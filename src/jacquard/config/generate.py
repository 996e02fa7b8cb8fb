"""Every stage's settings together (``GenerateConfig``, saved with the dataset), read from TOML."""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from jacquard.config.annotate import AnnotationConfig
from jacquard.config.objects import ObjectConfig
from jacquard.config.render import RenderSettings
from jacquard.config.sim import FramingConfig, GripperConfig, PhysicsConfig, SettleConfig, TrialConfig
from jacquard.errors import DataError

EXECUTORS = ("local", "ray")  # where scenes and trials run: worker processes here, or Ray actors


def parse_objects_per_scene(value: object) -> tuple[int, int]:
    """``3``, ``"3"`` or ``"2-5"`` (drawn per scene from that range) → (fewest, most)."""
    if isinstance(value, int) and not isinstance(value, bool):
        lo = hi = value
    elif isinstance(value, str):
        parts = value.split("-")
        try:
            lo, hi = (int(parts[0]), int(parts[-1])) if len(parts) <= 2 else (0, -1)
        except ValueError:
            raise ValueError(f"objects per scene must look like 3 or 2-5, got {value!r}") from None
    elif isinstance(value, list | tuple) and len(value) == 2:
        lo, hi = (int(v) for v in value)
    else:
        raise ValueError(f"objects per scene must look like 3 or 2-5, got {value!r}")
    if not 1 <= lo <= hi:
        raise ValueError(f"objects per scene: need 1 <= fewest <= most, got {value!r}")
    return lo, hi


class ClutterConfig(BaseModel):
    """Scenes of several objects (``--objects-per-scene``): the paper's stated future work."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    objects_per_scene: tuple[int, int] = Field(
        (1, 1), description="objects in a scene: N, or a range a-b drawn per scene (1: one object per "
        "scene, as real Jacquard)")
    drop_xy_radius: float = Field(0.12, gt=0, description="each object dropped over a disc of this "
                                  "radius around the optical axis, m")
    redraws: int = Field(4, ge=0, description="a scene whose objects do not come to rest wholly in "
                         "view is dropped again with new poses, at most this many times")

    @field_validator("objects_per_scene", mode="before")
    @classmethod
    def _range(cls, value: object) -> tuple[int, int]:
        return parse_objects_per_scene(value)

    @property
    def enabled(self) -> bool:
        """Whether scenes are cluttered (laid out and recorded as such, even when one is drawn)."""
        return self.objects_per_scene != (1, 1)


class GenerateConfig(BaseModel):
    """Every setting of every stage; saved with the dataset."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    seed: int = Field(0, description="global seed: every seed of a scene derives from it and the "
                      "scene's name")
    scenes_per_object: int = Field(5, ge=1, description="scenes generated per object")
    resolution: int = Field(1024, ge=16, description="image width and height, px")
    objects: ObjectConfig = Field(default_factory=ObjectConfig)
    physics: PhysicsConfig = Field(default_factory=PhysicsConfig)
    settle: SettleConfig = Field(default_factory=SettleConfig)
    framing: FramingConfig = Field(default_factory=FramingConfig)
    gripper: GripperConfig = Field(default_factory=GripperConfig)
    trial: TrialConfig = Field(default_factory=TrialConfig)
    annotation: AnnotationConfig = Field(default_factory=AnnotationConfig)
    render: RenderSettings = Field(default_factory=RenderSettings)
    clutter: ClutterConfig = Field(default_factory=ClutterConfig)

    @classmethod
    def load(cls, path: str | Path | None = None, overrides: dict | None = None) -> GenerateConfig:
        """Settings from a TOML file (any subset, nested by stage), then non-None ``overrides``."""
        import tomllib

        data: dict = {}
        if path is not None:
            try:
                data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
            except FileNotFoundError:
                raise DataError(path, "file is missing") from None
            except tomllib.TOMLDecodeError as e:
                raise DataError(path, f"invalid TOML ({e})") from None
        merged = merge_settings(data, overrides or {})
        try:
            return cls.model_validate(merged)
        except ValidationError as e:
            where = path if path is not None else "<options>"
            first = e.errors()[0]
            loc = ".".join(str(x) for x in first["loc"])
            raise DataError(where, f"bad setting {loc}: {first['msg']}") from None


def merge_settings(base: dict, overrides: dict) -> dict:
    """Deep-merge ``overrides`` into ``base``, skipping None values (options not given)."""
    out = dict(base)
    for key, value in overrides.items():
        if isinstance(value, dict):
            sub = merge_settings(out.get(key, {}) if isinstance(out.get(key), dict) else {}, value)
            if sub:
                out[key] = sub
        elif value is not None:
            out[key] = value
    return out
