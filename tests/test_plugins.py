"""Which classes a checkpoint may name: ccrl's own and installed ``ccrl.plugins`` entry points."""

import sys

from ccrl.training.plugins import is_ccrl_class, untrusted_code


def test_ccrl_registry_names_and_classes_are_trusted():
    config = {"model": {"map_encoder": "conv", "sensor_encoder": "ccrl.agent.models.MLPSensorEncoder"},
              "env": {"lidar": {"model": "sampled"}}}
    assert untrusted_code(config) == []


def test_a_ccrl_module_attribute_that_is_not_a_ccrl_class_is_not_trusted():
    assert not is_ccrl_class("ccrl.training.checkpoint:os")  # a module ccrl imports
    assert not is_ccrl_class("ccrl.env.lidar:torch")
    assert not is_ccrl_class("ccrl.no_such_module:X")
    config = {"model": {"map_encoder": "ccrl.training.checkpoint:torch"}}
    assert untrusted_code(config) == [("model.map_encoder", "ccrl.training.checkpoint:torch")]


def test_an_installed_entry_point_is_trusted_without_importing_it(tmp_path, monkeypatch):
    info = tmp_path / "myplugin-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: myplugin\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text("[ccrl.plugins]\nlidar = myplugin_mod:MyLidar\n")
    config = {"env": {"lidar": {"model": "myplugin_mod:MyLidar"}},
              "model": {"map_encoder": "myplugin_mod:Other"}}
    assert untrusted_code(config) == [("model.map_encoder", "myplugin_mod:Other"),
                                      ("env.lidar.model", "myplugin_mod:MyLidar")]
    monkeypatch.syspath_prepend(str(tmp_path))
    assert untrusted_code(config) == [("model.map_encoder", "myplugin_mod:Other")]
    assert "myplugin_mod" not in sys.modules


def test_keys_set_on_the_command_line_are_not_checked():
    config = {"env": {"lidar": {"model": "this:x"}}}
    assert untrusted_code(config, ignore=("env.lidar.model",)) == []
