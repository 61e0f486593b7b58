"""The command line's conventions: version, ``python -m``, help that loads nothing heavy and shows
every default, usage errors in one line."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from surgeme.cli import COMMANDS, main

HEAVY = ("torch", "xgboost", "sklearn", "matplotlib", "cv2", "umap", "av")


def test_version_and_python_dash_m() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "surgeme", "--version"], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 0 and re.fullmatch(r"surgeme \d+\.\d+\.\d+\n", result.stdout)


def test_help_of_every_command_loads_no_heavy_library() -> None:
    script = (
        "import sys\n"
        "from surgeme.cli import main\n"
        f"for argv in [['--help'], *[[c, '--help'] for c in {sorted(COMMANDS)!r}]]:\n"
        "    try:\n"
        "        main(argv)\n"
        "    except SystemExit:\n"
        "        pass\n"
        f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))\n"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().splitlines()[-1] == "[]"


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_help_shows_defaults_and_speaks_to_users(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_status:
        main([command, "--help"])
    assert exit_status.value.code == 0
    text = capsys.readouterr().out
    valued = re.findall(r"^\s+(?:-\w, )?(--[a-z][a-z0-9-]*) [A-Z_]+", text, flags=re.MULTILINE)
    assert "(default:" in text or not valued, text
    assert "--quiet" in text and "--verbose" in text
    assert not re.search(r"\bissue\b|\bsession\b", text, flags=re.IGNORECASE), text


def test_a_usage_error_is_one_line_and_exit_status_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_status:
        main(["train", "store", "run", "--epochs", "many"])
    assert exit_status.value.code == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1 and "--epochs" in lines[0], lines
