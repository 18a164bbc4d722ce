import textwrap

import pytest


@pytest.fixture
def write_spec(tmp_path):
    """Write a SWEEP.toml (dedented) into tmp_path and return its path."""

    def _write(text: str, name: str = "SWEEP.toml"):
        p = tmp_path / name
        p.write_text(textwrap.dedent(text))
        return p

    return _write
