"""The README's Python API section runs as written, so it cannot drift from the code."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def _python_blocks(section: str) -> list[str]:
    """The ```python blocks of the README section headed `## {section}`."""
    text = README.read_text()
    start = text.index(f"\n## {section}\n")
    end = text.find("\n## ", start + 1)
    body = text[start : end if end != -1 else None]
    return re.findall(r"```python\n(.*?)```", body, flags=re.S)


def test_the_section_has_a_block():
    assert _python_blocks("Python API")


def test_the_python_api_blocks_run(tmp_path):
    for code in _python_blocks("Python API"):
        if "train_student(" in code:  # the pipeline block: it ends with a real assessment
            code += "\nassert len(data.obs_train) > 0 and data.obs_train.shape[1:] == (201,)"
            code += "\nassert data.act_train.shape == (len(data.obs_train), 25)"
            code += "\nassert student.params.shape == (7289,) and np.isfinite(student.params).all()"
            code += "\nassert len(report['verdict']) == len(teachers)"
            code += "\nassert np.isfinite(report['mean_ratio'])"
        # `python -c`: spawned workers then do not re-run the block (it has no __main__ guard)
        out = subprocess.run(
            [sys.executable, "-c", code],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert out.returncode == 0, out.stderr[-3000:]
