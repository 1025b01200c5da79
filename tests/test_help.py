"""``python -m haul --help``: one screen that explains haul; ``--help GROUP`` describes options."""
import re
import os
import subprocess
import sys

from haul.help import first_sentence, short


def haul(*args, cwd):
    env = dict(os.environ)
    env.pop("HAUL_CONFIG_DIR", None)
    return subprocess.run([sys.executable, "-m", "haul", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


def test_help_is_one_screen_with_tasks_groups_examples_and_results(tmp_path):
    p = haul("--help", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    out = p.stdout
    assert len(out.splitlines()) <= 50, f"{len(out.splitlines())} lines"
    assert "_schema" not in out and "== Config ==" not in out and "Powered by Hydra" not in out
    assert "human activity unified learning" in out
    for task in ("run", "summary", "list", "classify", "imitate"):
        assert f"task={task} " in out
    groups = {line.split()[0]: line for line in out.splitlines() if line.startswith("  ") and len(line.split()) > 1}
    assert "gmm" in groups["encoder"] and "msr" in groups["dataset"] and "individual" in groups["mode"]
    assert "python -m haul +dataset=msr encoder.K=10 mode=batch" in out
    assert sum(line.lstrip().startswith("python -m haul") for line in out.splitlines()) >= 5
    assert "outputs/" in out and "report.html" in out
    assert not (tmp_path / "outputs").exists()


def test_help_on_a_group_lists_its_options_with_descriptions(tmp_path):
    p = haul("--help", "encoder", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    lines = {ln.split()[0]: ln for ln in p.stdout.splitlines() if ln.startswith("  ")}
    assert "fitted by batched EM" in lines["gmm"] and "gmm_schema" not in p.stdout
    from hydra import initialize_config_module

    from haul.help import group_help
    from haul.schema import register_configs

    register_configs()
    with initialize_config_module(config_module="haul.config", version_base=None):
        from haul.help import group_page

        page = group_page("dataset")
    assert "+dataset=OPTION" in page and "MSR Daily Activity 3D" in page
    assert group_help(["--help", "nosuchgroup"]) == 2 and group_help(["encoder.K=3"]) is None


def test_first_sentence_of_the_opening_comment():
    text = "# One DMP (Ijspeert et al. 2013) per feature and\n# dimension. More text.\nname: x\n# later\n"
    assert first_sentence(text) == "One DMP (Ijspeert et al. 2013) per feature and dimension"
    assert first_sentence("name: x\n") == ""
    assert short("Label new recordings with a saved model: task=classify model=RUN_DIR/model.pt input=FILE_OR_DIR",
                 limit=60) == "Label new recordings with a saved model"


def test_task_list_listing_has_every_group_with_descriptions():
    from hydra import initialize_config_module

    from haul.help import options_listing
    from haul.schema import register_configs

    register_configs()
    with initialize_config_module(config_module="haul.config", version_base=None):
        text = options_listing()
    assert "encoder (encoder=OPTION):" in text and "dataset (+dataset=OPTION):" in text
    assert re.search(r"^  gmm +One GMM per feature over \(time, xi\), fitted by batched EM", text, re.M), text
    assert "_schema" not in text
