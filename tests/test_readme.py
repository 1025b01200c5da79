"""The README's two set-up commands come first, and CI runs exactly the second one."""
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def readme_commands():
    lines = (REPO / "README.md").read_text().splitlines()
    start = lines.index("```bash") + 1
    return lines[start], lines[start + 1]


def test_readme_starts_with_the_two_setup_commands():
    lines = (REPO / "README.md").read_text().splitlines()
    assert lines[2] == "```bash", "the set-up commands must be the README's first lines"
    install_run, install_test = readme_commands()
    assert "torch==2.13.0" in install_run and install_run.endswith("python -m haul")
    assert "torch==2.13.0" in install_test and install_test.endswith("python -m pytest")


def test_ci_runs_the_readme_test_command():
    ci = (REPO / ".ci" / "run").read_text().splitlines()
    # `set -e` does not stop inside an && chain: a failed install must end the run, not pass
    assert readme_commands()[1] + " || exit $?" in ci
    chains = [line for line in ci if "&&" in line and not line.lstrip().startswith(("#", "("))]
    assert chains and all(line.endswith("|| exit $?") for line in chains), chains
