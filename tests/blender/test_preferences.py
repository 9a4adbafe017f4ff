"""The add-on preferences' defaults, used by the operators when the scene sets none
(installed extension)."""

import bpy
import pytest


@pytest.fixture
def preferences(facemorph):
    """The installed extension's preferences, restored afterwards."""
    prefs = bpy.context.preferences.addons[facemorph.operators.ui.preferences.ADDON_NAME].preferences
    saved = {name: getattr(prefs, name) for name in ("default_reference", "default_prior", "texture_size")}
    yield prefs
    for name, value in saved.items():
        setattr(prefs, name, value)


def test_register_scan_takes_the_texture_size_of_the_preferences_until_the_scene_sets_one(
        facemorph, preferences, load_sample):
    _, scan, _ = load_sample("anna_smile")
    job = facemorph.operators.ops.registration.RegistrationJob
    preferences.texture_size = 128
    assert job.from_context(bpy.context, scan).texture_size == 128
    bpy.context.scene.facemorph.texture_size = 256
    assert job.from_context(bpy.context, scan).texture_size == 256


def test_register_scan_loads_the_default_reference_when_the_scene_has_none(facemorph, preferences, load_sample):
    reference, scan, _ = load_sample("anna_smile")
    bpy.data.objects.remove(reference)
    bpy.context.scene.facemorph.reference = None
    preferences.default_reference = ""
    assert not bpy.ops.facemorph.register_scan.poll()
    preferences.default_reference = str(facemorph.operators.cli.samples.read_reference().closed_path.with_name("reference.json"))
    assert bpy.ops.facemorph.register_scan.poll()
    assert bpy.ops.facemorph.register_scan() == {"FINISHED"}
    loaded = bpy.context.scene.facemorph.reference
    assert loaded is not None and len(loaded.data.vertices) == len(bpy.data.objects["anna_smile_registered"].data.vertices)
    assert bpy.context.view_layer.objects.active == scan and not loaded.select_get()


def test_a_bad_default_reference_is_refused_by_name(facemorph, preferences, load_sample, tmp_path):
    reference, _, _ = load_sample("anna_smile")
    bpy.data.objects.remove(reference)
    bpy.context.scene.facemorph.reference = None
    preferences.default_reference = str(tmp_path / "missing.json")
    with pytest.raises(RuntimeError, match="Default Reference .*missing.json"):
        bpy.ops.facemorph.register_scan()
    assert "anna_smile_registered" not in bpy.data.objects


def test_transfer_prior_uses_the_default_prior_unless_given_one(facemorph, preferences, load_sample, tmp_path):
    load_sample("anna_smile")
    preferences.default_prior = str(tmp_path / "my_prior.npz")
    with pytest.raises(RuntimeError, match="my_prior.npz"):
        bpy.ops.facemorph.transfer_prior()
    with pytest.raises(RuntimeError, match="other_prior.npz"):
        bpy.ops.facemorph.transfer_prior(prior=str(tmp_path / "other_prior.npz"))
