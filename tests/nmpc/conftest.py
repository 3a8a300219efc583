"""Fixtures of the NMPC swing-up tests."""

from __future__ import annotations

import pytest
import yaml

from pendid.config import load_config
from pendid.errors import ConfigError
from pendid.nmpc import parse_swingup_config

from tests.paths import CONFIGS


@pytest.fixture
def refuses_swingup_change(tmp_path):
    """``check(config, change, match)``: ``configs/<config>`` with ``change(swingup_section)`` applied is refused.

    The changed config is written to ``tmp_path``; parsing its ``swingup:`` section must raise one
    :class:`ConfigError` line that names the file and matches ``match``.
    """

    def check(config: str, change, match: str) -> None:
        raw = yaml.safe_load((CONFIGS / config).read_text())
        change(raw["swingup"])
        path = tmp_path / "bad.yaml"
        path.write_text(yaml.safe_dump(raw, sort_keys=False))
        with pytest.raises(ConfigError, match=match) as info:
            parse_swingup_config(load_config(path))
        assert str(path) in str(info.value) and "\n" not in str(info.value)

    return check
