"""docs/configs.md is generated from the typed configs and must not fall behind them."""

from pathlib import Path

from neorl_torch.docs_configs import reference

ROOT = Path(__file__).resolve().parents[1]


def test_config_reference_is_up_to_date():
    written = (ROOT / "docs" / "configs.md").read_text()
    assert written == reference() + "\n", (
        "docs/configs.md is out of date: run python -m neorl_torch.docs_configs > docs/configs.md"
    )


def test_config_reference_lists_every_field():
    from dataclasses import fields

    from neorl_torch.agent.config import AgentConfig
    from neorl_torch.studies.neorl_arm import NeoRLArmParams
    from neorl_torch.studies.spec import StudySpec
    from neorl_torch.train.config import TrainConfig

    text = reference()
    for cls in (AgentConfig, NeoRLArmParams, StudySpec, TrainConfig):
        for f in fields(cls):
            assert f"- `{f.name}` (" in text, f"{cls.__name__}.{f.name} is missing"
