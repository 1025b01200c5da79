"""``python -m haul.report FOLDER``: (re)write report.html of a finished run folder or sweep folder."""
from __future__ import annotations

import sys
from pathlib import Path


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1 or args[0].startswith("-"):
        print("usage: python -m haul.report RUN_OR_SWEEP_FOLDER", file=sys.stderr)
        return 2
    folder = Path(args[0])
    if (folder / "metrics.json").is_file():
        from haul.report.run_page import render_folder

        print(f"written: {render_folder(folder)}")
        return 0
    if folder.is_dir() and any(folder.glob("*/metrics.json")):
        from haul.report.sweep_page import write_sweep_report

        print(write_sweep_report(folder))
        return 0
    print(f"haul.report: error: {folder} holds no metrics.json (nor job folders with one)", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
