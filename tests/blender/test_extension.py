"""The built extension: zips per platform, a clean register cycle, the command line."""

import zipfile

import addon_utils
import bpy

import facemorph_cli

PLATFORM_SCIPY_TAGS = {
    "linux_x64": "manylinux", "windows_x64": "win_amd64",
    "macos_arm64": "arm64", "macos_x64": "macosx_10",
}


def test_one_validated_zip_per_platform_with_its_own_wheels(built_zips):
    assert sorted(p.name for p in built_zips) == sorted(
        f"facemorph-0.1.0-{platform}.zip" for platform in PLATFORM_SCIPY_TAGS)
    for path in built_zips:
        names = zipfile.ZipFile(path).namelist()
        scipy_wheels = [n for n in names if n.startswith("wheels/scipy-")]
        platform = path.stem.split("-")[-1]
        assert len(scipy_wheels) == 1 and PLATFORM_SCIPY_TAGS[platform] in scipy_wheels[0]
        assert any(n.startswith("wheels/scikit_image-") for n in names)
        assert not any(n.startswith(("tests/", "benchmarks/", ".venv", "wheels/numpy")) for n in names)
        assert "facemorph_addon/geometry/mesh.py" in names and "operators/cli/main.py" in names


def test_installed_extension_is_the_zip_not_the_source_tree(facemorph):
    assert facemorph.__name__ == facemorph_cli.MODULE
    assert str(facemorph_cli.ROOT) not in facemorph.__file__


def facemorph_registrations():
    """Names of everything facemorph registers with Blender."""
    types = {name for name in dir(bpy.types) if name.upper().startswith("FACEMORPH")}
    scene_properties = {name for name in bpy.types.Scene.bl_rna.properties.keys() if name.startswith("facemorph")}
    object_properties = {name for name in bpy.types.Object.bl_rna.properties.keys() if name.startswith("facemorph")}
    return types | scene_properties | object_properties


def test_register_unregister_register_leaves_nothing_behind(facemorph):
    registered = facemorph_registrations()
    handlers_before = {name: len(getattr(bpy.app.handlers, name)) for name in dir(bpy.app.handlers)
                       if isinstance(getattr(bpy.app.handlers, name), list)}
    addon_utils.disable(facemorph_cli.MODULE, default_set=True)
    assert facemorph_registrations() == set()
    assert facemorph.operators._cli_handle is None
    for cycle in range(2):
        addon_utils.enable(facemorph_cli.MODULE, default_set=True, handle_error=None)
        assert facemorph_registrations() == registered
        assert facemorph.operators._cli_handle is not None
        if cycle == 0:
            addon_utils.disable(facemorph_cli.MODULE, default_set=True)
    handlers_after = {name: len(getattr(bpy.app.handlers, name)) for name in handlers_before}
    assert handlers_after == handlers_before


def test_help_lists_the_subcommands(cli, capsys):
    assert cli("--help") == 0
    text = capsys.readouterr().out
    assert "blender -c facemorph" in text
    for command in ("demo", "make-samples"):
        assert command in text


def test_every_subcommand_s_help_prints_its_text_as_written(facemorph, cli, capsys):
    parser = facemorph.operators.cli.main.build_parser()
    commands = next(action for action in parser._actions if action.dest == "command").choices
    assert {"register", "detect-landmarks", "transfer-model", "make-prior"} <= set(commands)
    for command in commands:
        assert cli(command, "--help") == 0
        text = capsys.readouterr().out
        assert f"blender -c facemorph {command}" in text and "%%" not in text


def test_bad_usage_and_failures_give_non_zero_exit_codes(cli, tmp_path, capsys):
    assert cli() == 2
    assert cli("no-such-command") == 2
    assert cli("demo") == 2
    assert cli("demo", "-o", tmp_path / "out", "--samples", tmp_path / "missing") == 2
    assert "missing" in capsys.readouterr().err
