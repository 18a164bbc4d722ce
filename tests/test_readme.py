"""The README's Python examples run as written (headless)."""

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def _python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


@pytest.mark.slow
@pytest.mark.parametrize("index", range(len(_python_blocks())))
def test_readme_python_block_runs(index):
    code = _python_blocks()[index]
    namespace: dict = {}
    exec(compile(code, f"README.md[python block {index}]", "exec"), namespace)


def test_readme_has_python_examples_and_the_two_quick_start_commands():
    text = README.read_text()
    assert _python_blocks()
    block = re.search(r"## Quick start\n\n```bash\n(.*?)```", text, flags=re.S).group(1)
    lines = [line for line in block.strip().splitlines() if line.strip()]
    assert len(lines) == 2
    assert lines[0].startswith("pip install . && piezoavc ")
    assert lines[1] == 'pip install ".[test]" && python -m pytest'
