"""The README's Python API block runs as written, as a script from the repository's root."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def readme_block(heading: str, language: str = "python") -> str:
    """The first ``language`` code block after ``heading`` in the README."""
    text = (ROOT / "README.md").read_text()
    start = text.index(heading)
    match = re.compile(rf"```{language}\n(.*?)```", re.DOTALL).search(text, start)
    assert match is not None, f"no {language} block after {heading!r}"
    return match.group(1)


def test_the_python_api_block_runs_as_a_script(tmp_path):
    script = tmp_path / "my_study.py"
    script.write_text(readme_block("## Python API"))
    work = tmp_path / "work"
    (work / "benchmarks" / "baselines").mkdir(parents=True)
    shutil.copy(ROOT / "benchmarks" / "baselines" / "ci.json", work / "benchmarks" / "baselines" / "ci.json")
    result = subprocess.run([sys.executable, str(script)], cwd=work, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "[]" in result.stdout.splitlines()  # the reduced suite did not regress
    assert (work / "runs" / "j" / "result.json").is_file() and (work / "runs" / "j" / "replay.gif").is_file()
    assert any(p.suffix == ".png" for p in (work / "runs" / "j").iterdir())
