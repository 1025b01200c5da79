"""The registry mechanism: add/get, duplicate refusal, unknown names, plugin loading."""
import re

import pytest

from haul.registry import KINDS, Registries, Registry, RegistryError, build_registries


def test_add_get_and_names():
    r = Registry("encoders")
    obj = r.add("x", int)
    assert obj is int and r.get("x") is int and r.names() == ["x"] and "x" in r


def test_duplicate_name_refused_with_both_origins():
    r = Registry("encoders")
    r.add("gmm", int, origin="haul")
    with pytest.raises(RegistryError, match=r"encoders: the name 'gmm' is already registered by haul.*plugin 'p'"):
        r.add("gmm", float, origin="plugin 'p'")


def test_unknown_name_lists_known():
    r = Registry("robots")
    r.add("nao", object)
    with pytest.raises(RegistryError, match=r"robots: no component named 'pepper'; known: nao"):
        r.get("pepper")


def test_every_kind_has_a_registry_and_core_components():
    reg = build_registries(load_plugins=False)
    assert set(reg.kinds()) == set(KINDS)
    assert {"synthetic", "msr", "msr_action3d", "utkinect", "ntu_rgbd", "hdm05", "cmu"} <= set(reg.sources.names())
    assert {"kinect20", "msr_action3d20", "kinect25", "mocap31", "shared"} <= set(reg.skeletons.names())
    assert "limb_diff" in reg.features and "dtw" in reg.aligners
    assert "gmm" in reg.encoders and "svm" in reg.classifiers


def test_fresh_registries_are_independent():
    a, b = build_registries(load_plugins=False), build_registries(load_plugins=False)
    a.sources.add("extra", object)
    assert "extra" not in b.sources


def test_a_plugin_clashing_with_core_is_refused(monkeypatch):
    import importlib.metadata as md

    from haul import registry

    ep = md.EntryPoint(name="clash", value="tests.clash_plugin:register", group=registry.ENTRY_POINT_GROUP)
    monkeypatch.setattr(registry, "plugin_entry_points", lambda: [ep])
    reg = build_registries()  # refused with a warning; haul goes on with its own msr
    assert reg.plugins == [] and reg.failed_plugins[0][0] == "clash"
    assert re.search(r"sources: the name 'msr' is already registered by haul.*plugin 'clash'", reg.failed_plugins[0][1])
    assert reg.sources.entry("msr").origin == "haul"


def test_a_plugin_whose_register_fails_is_skipped_and_undone(monkeypatch, tmp_path):
    import importlib.metadata as md

    from haul import registry

    mod = tmp_path / "half_plugin_xyz.py"
    mod.write_text("def register(reg):\n    reg.encoders.add('half', object)\n    raise RuntimeError('boom')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    ep = md.EntryPoint(name="half", value="half_plugin_xyz:register", group=registry.ENTRY_POINT_GROUP)
    monkeypatch.setattr(registry, "plugin_entry_points", lambda: [ep])
    reg = build_registries()
    assert "half" not in reg.encoders and "gmm" in reg.encoders
    assert "failed to register" in reg.failed_plugins[0][1] and "boom" in reg.failed_plugins[0][1]


def test_unknown_kind_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no registry kind"):
        Registries().widgets


def test_a_plugin_that_fails_to_import_is_skipped_with_a_warning(monkeypatch, caplog):
    import importlib.metadata as md

    from haul import registry

    ep = md.EntryPoint(name="broken", value="no_such_module_xyz:register", group=registry.ENTRY_POINT_GROUP)
    monkeypatch.setattr(registry, "plugin_entry_points", lambda: [ep])
    reg = build_registries()
    assert reg.plugins == [] and reg.failed_plugins[0][0] == "broken"
    assert "plugin 'broken' (no_such_module_xyz:register) failed to import" in caplog.text
    assert "msr" in reg.sources


def test_a_components_one_line_doc_is_its_docstrings_first_sentence_plain():
    from haul.registry import doc_line

    doc = """:class:`~haul.features.CombinedFeatures` over ``(t, xi)`` of the
    `shared` joints, e.g. the arms. More after it.

    A second paragraph."""
    assert doc_line(doc) == "CombinedFeatures over (t, xi) of the shared joints, e.g. the arms"
    assert doc_line("") == "" and doc_line("One line.") == "One line"
    assert doc_line("First part\n    of it\n    \n    Next paragraph.") == "First part of it"  # a blank line of spaces
    reg = Registries()
    reg.sources.add("x", type("X", (), {"__doc__": "Files named ``<a>__<b>.csv``.\n\n    Details."}), origin="test")
    assert next(iter(reg.sources)).doc == "Files named <a>__<b>.csv"
