"""The CLI's help shows each setting's own description, choices and default, never a copy by hand."""

from __future__ import annotations

import re

import pytest
from typer.testing import CliRunner

from jacquard.cli import about, app
from jacquard.config.annotate import SamplerConfig
from jacquard.config.generate import EXECUTORS, GenerateConfig
from jacquard.config.learn import MODEL_NAMES, SPLIT_KINDS, TrainConfig
from jacquard.config.objects import SIZE_LAWS, ObjectConfig
from jacquard.config.render import IR_MODES, RenderConfig, RenderSettings
from jacquard.service.settings import Limits, ServiceSettings


def help_text(command: str) -> str:
    """The command's help as one line of words (rich wraps it into a box)."""
    out = CliRunner().invoke(app, [command, "--help"], env={"COLUMNS": "200"}).output
    return " ".join(re.sub(r"[│╭╮╰╯─]", " ", out).split())


def test_about_reads_the_setting_itself():
    candidates = SamplerConfig().candidates
    assert about(SamplerConfig, "candidates") == f"Candidates drawn per scene (default: {candidates})."
    law = about(ObjectConfig, "size_law", SIZE_LAWS)
    assert law.startswith("How the longest side is drawn") and "one of uniform, log-uniform, metric" in law
    assert law.endswith(f"(default: {ObjectConfig().size_law}).")
    assert about(Limits, "max_upload_bytes", shown=lambda b: f"{b // 2**20} MB").endswith("(default: 8 MB).")


@pytest.mark.parametrize(("command", "expected"), [
    ("generate", [about(GenerateConfig, "scenes_per_object"), about(SamplerConfig, "candidates"),
                  about(GenerateConfig, "resolution"), about(GenerateConfig, "seed"),
                  about(ObjectConfig, "size_law", SIZE_LAWS), about(ObjectConfig, "gripper_fit"),
                  " or ".join(EXECUTORS)]),
    ("render", [about(RenderConfig, "samples"), about(RenderSettings, "ir", IR_MODES)]),
    ("serve", [about(Limits, "max_grasps_per_request"), about(Limits, "rate_burst"),
               about(ServiceSettings, "port"), about(ServiceSettings, "workers"),
               about(ServiceSettings, "executor", EXECUTORS)]),
    ("train", [about(TrainConfig, "iterations"), about(TrainConfig, "model", MODEL_NAMES),
               about(TrainConfig, "folds")]),
    ("crossval", [about(TrainConfig, "batch"), about(TrainConfig, "split", SPLIT_KINDS)]),
])
def test_each_command_shows_its_settings_defaults(command, expected):
    shown = help_text(command)
    for text in expected:
        assert " ".join(text.split()) in shown, text
    # The defaults are the models' own: the render samples default is RenderConfig's (1), not a copy.
    if command == "render":
        assert f"(default: {RenderConfig().samples})" in shown


def test_size_law_choices_are_the_settings_own():
    assert ObjectConfig.model_fields["size_law"].annotation.__args__ == SIZE_LAWS
    assert RenderSettings.model_fields["ir"].annotation.__args__ == IR_MODES


def test_a_dataclass_setting_is_described_too_and_the_model_list_is_the_models():
    from jacquard.learn.models import MODELS

    iterations = TrainConfig('x').iterations
    assert about(TrainConfig, "iterations") == f"Training iterations (default: {iterations})."
    assert about(TrainConfig, "textures").endswith("(default: none).")
    assert tuple(MODELS) == MODEL_NAMES


def test_the_readme_lists_each_choice_as_the_settings_do():
    """The README's command table spells the choices (``--size-law a\\|b\\|c``): the settings' own lists."""
    from pathlib import Path

    from jacquard.config.learn import DEPTHS, INPUT_KINDS

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    lists = {"--size-law": SIZE_LAWS, "--executor": EXECUTORS, "--ir": IR_MODES, "--model": MODEL_NAMES,
             "--input": INPUT_KINDS, "--depth": DEPTHS, "--split": SPLIT_KINDS}
    for option, choices in lists.items():
        written = re.findall(rf"{option} ([a-z-]+(?:\\\|[a-z-]+)+)", readme)
        assert written, option
        for spelt in written:
            assert set(spelt.split("\\|")) == set(choices), (option, spelt)
