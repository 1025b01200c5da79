"""Gathering a sweep's metrics.json files into the paper's Tables I/II layout."""
import json

from haul.tables import main


def write(root, i, mode, K, acc):
    d = root / f"{i}_mode={mode},encoder.K={K}"
    d.mkdir(parents=True)
    (d / "metrics.json").write_text(json.dumps({
        "dataset": "hdm05", "protocol": "loso", "mode": mode, "accuracy": acc,
        "representation": {"encoder": "gmm", "K": K}, "test_instances": 10}))


def test_tables_markdown_and_csv(tmp_path, capsys):
    for i, (mode, K, acc) in enumerate([("individual", 5, 0.9293), ("batch", 5, 0.8636),
                                        ("individual", 10, 0.9192), ("batch", 10, 0.8409)]):
        write(tmp_path, i, mode, K, acc)
    (tmp_path / "multirun.yaml").write_text("x: 1\n")
    assert main([str(tmp_path)]) == 0
    md = (tmp_path / "accuracy_table.md").read_text()
    assert "| # of Gaussian components | 5 | 10 |" in md
    assert "| Individual mode | 92.93% | 91.92% |" in md and "| Batch mode | 86.36% | 84.09% |" in md
    lines = (tmp_path / "accuracy_table.csv").read_text().splitlines()
    assert lines[0].startswith("dataset,protocol,encoder,mode,K,accuracy") and len(lines) == 5


def test_tables_errors(tmp_path, capsys):
    assert main([str(tmp_path / "nope")]) == 2
    assert main([str(tmp_path)]) == 2
    assert "no metrics.json" in capsys.readouterr().err
