"""Every stage's settings together (``GenerateConfig``, saved with the dataset), read from TOML."""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from jacquard.config.annotate import AnnotationConfig
from jacquard.config.objects import ObjectConfig
from jacquard.config.render import RenderSettings
from jacquard.config.sim import FramingConfig, GripperConfig, PhysicsConfig, SettleConfig, TrialConfig
from jacquard.errors import DataError

EXECUTORS = ("local", "ray")  # where scenes and trials run: worker processes here, or Ray actors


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
