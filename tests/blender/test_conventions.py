"""Blender's conventions on the installed extension: tooltips, property descriptions, menus,
panels that hold the options and add-on preferences."""

import bpy

import recording_layout


def undescribed(rna, owner):
    """``owner.property`` names of the visible properties of ``rna`` that lack a description."""
    return [f"{owner}.{prop.identifier}" for prop in rna.properties
            if prop.identifier != "rna_type" and not prop.is_hidden and not prop.description]


def test_tooltips_are_one_line_and_every_property_is_described(facemorph):
    operators = {name: getattr(bpy.ops.facemorph, name).get_rna_type() for name in dir(bpy.ops.facemorph)}
    assert len(operators) >= 13
    assert [name for name, rna in operators.items() if not rna.description or "\n" in rna.description] == []
    lacking = [entry for name, rna in operators.items() for entry in undescribed(rna, name)]
    lacking += undescribed(bpy.types.Scene.bl_rna.properties["facemorph"].fixed_type, "scene.facemorph")
    for owner in (bpy.types.Scene, bpy.types.Object):
        lacking += [f"{owner.__name__}.{prop.identifier}" for prop in owner.bl_rna.properties
                    if prop.identifier.startswith("facemorph") and not prop.description]
    assert lacking == []


def test_menus_lead_to_the_tools(facemorph):
    menus = facemorph.operators.ui.menus
    found = {}
    for menu, draw in menus.MENU_ENTRIES:
        assert draw in getattr(bpy.types, menu).draw._draw_funcs
        layout = recording_layout.RecordingLayout()
        draw(type("Menu", (), {"layout": layout})(), bpy.context)
        found[menu] = layout.operators
    object_menu = recording_layout.draw(menus.FACEMORPH_MT_object, bpy.context).operators
    assert {"facemorph.import_landmarks", "facemorph.load_reference"} <= set(found["TOPBAR_MT_file_import"])
    assert {"facemorph.export_landmarks", "facemorph.save_reference"} <= set(found["TOPBAR_MT_file_export"])
    assert "facemorph.register_scan" in object_menu and "facemorph.make_reference" in object_menu
    assert "facemorph.random_face" in found["MESH_MT_shape_key_context_menu"]
    for idname in object_menu + [name for names in found.values() for name in names]:
        assert hasattr(bpy.types, f"FACEMORPH_OT_{idname.split('.')[1]}"), idname


def test_the_fill_holes_panel_holds_its_options(facemorph, empty_scene):
    panel = recording_layout.draw(facemorph.operators.ops.fill_holes.FACEMORPH_PT_fill_holes, bpy.context)
    assert panel.props == ["facemorph_fill_method", "facemorph_fill_output"]
    assert panel.operators == ["facemorph.fill_holes"]


def test_build_model_writes_into_the_preferences_model_folder(facemorph, empty_scene, tmp_path):
    preferences = facemorph.operators.ui.preferences
    examples = bpy.data.collections.new("faces")
    assert preferences.default_model_path(bpy.context, examples) is None
    preferences.addon_preferences(bpy.context).model_folder = str(tmp_path)
    assert preferences.default_model_path(bpy.context, examples) == tmp_path / "faces.npz"
    bpy.context.scene.facemorph.examples = examples
    assert bpy.ops.facemorph.build_model.poll()
    preferences.addon_preferences(bpy.context).model_folder = ""
