"""Operators and panel of the model head's sliders: random face, reset, fit, remove and
transfer expression."""

import bpy
import numpy as np

from ...facemorph_addon.files.reads import error_text
from ...facemorph_addon.models.coefficients import fit_coefficients
from ..data import mesh_data, model_head, model_texture, packed_model
from ..ui.panels import FacemorphPanel


class ModelHeadOperator:
    """Operators that act on the active model head.

    Those that also need a second selected mesh set ``needs_other`` (a test of that mesh,
    None counting as absent) and ``other_hint`` (what to select).
    """

    bl_options = {"REGISTER", "UNDO"}
    needs_other = None
    other_hint = ""

    @classmethod
    def poll(cls, context):
        if not model_head.is_model_head(context.active_object):
            cls.poll_message_set("Make a model head active (Build Model creates one)")
            return False
        if cls.needs_other is not None and not cls.needs_other(other_selected_mesh(context)):
            cls.poll_message_set(cls.other_hint)
            return False
        return True

    def model_or_report(self, context):
        try:
            return model_head.head_model(context.active_object)
        except (ValueError, OSError) as error:
            self.report({"ERROR"}, error_text(error))
            return None


def other_selected_mesh(context):
    """The one selected mesh other than the active object, or None."""
    others = [obj for obj in context.selected_objects if obj is not context.active_object and obj.type == "MESH"]
    return others[0] if len(others) == 1 else None


class FACEMORPH_OT_random_face(ModelHeadOperator, bpy.types.Operator):
    """Draw random identity coefficients from the model's prior (a new face per click)"""

    bl_idname = "facemorph.random_face"
    bl_label = "Random Face"

    seed: bpy.props.IntProperty(
        name="Seed", default=0, min=0, options={"SKIP_SAVE"},
        description="Seed of the random draw: the same seed gives the same face (unset: a new seed per click)")

    def execute(self, context):
        obj = context.active_object
        if not self.properties.is_property_set("seed"):
            self.seed = int(np.random.default_rng().integers(0, 2**31 - 1))
        count = len(model_head.prefixed_keys(obj, model_head.IDENTITY_PREFIX))
        model_head.set_coefficients(obj, model_head.IDENTITY_PREFIX,
                                    np.random.default_rng(self.seed).standard_normal(count))
        texture = model_texture.head_texture_model(obj, model_head.MODEL_PATH_PROPERTY)
        if texture is not None:
            model_texture.random_texture(obj, texture, self.seed)
        self.report({"INFO"}, f"random face on '{obj.name}' (seed {self.seed}: F9 to change or reuse it)")
        return {"FINISHED"}


class FACEMORPH_OT_reset_identity(ModelHeadOperator, bpy.types.Operator):
    """Set the identity sliders back to zero: the mean face"""

    bl_idname = "facemorph.reset_identity"
    bl_label = "Reset Identity"

    def execute(self, context):
        obj = context.active_object
        count = len(model_head.prefixed_keys(obj, model_head.IDENTITY_PREFIX))
        model_head.set_coefficients(obj, model_head.IDENTITY_PREFIX, np.zeros(count))
        self.report({"INFO"}, f"'{obj.name}': {count} identity sliders back to zero (the mean face)")
        return {"FINISHED"}


class FACEMORPH_OT_remove_expression(ModelHeadOperator, bpy.types.Operator):
    """Set every expression slider to zero, keeping the identity: the expression-free face (thesis fig. 5.3)"""

    bl_idname = "facemorph.remove_expression"
    bl_label = "Remove Expression"

    def execute(self, context):
        model = self.model_or_report(context)
        if model is None:
            return {"CANCELLED"}
        obj = context.active_object
        model_head.clear_expression(obj, model)
        self.report({"INFO"}, f"'{obj.name}': expression removed, identity kept")
        return {"FINISHED"}


class FACEMORPH_OT_fit_to_selected(ModelHeadOperator, bpy.types.Operator):
    """Set the sliders to the model's coefficients of the other selected mesh"""

    bl_idname = "facemorph.fit_to_selected"
    bl_label = "Fit to Selected"
    needs_other = staticmethod(lambda obj: obj is not None)
    other_hint = "Select one mesh in the model's topology, then the model head (active)"

    def execute(self, context):
        obj, target = context.active_object, other_selected_mesh(context)
        model = self.model_or_report(context)
        if model is None:
            return {"CANCELLED"}
        try:
            fit = fit_coefficients(model, mesh_data.mesh_vertices(target.data), name=f"'{target.name}'")
        except ValueError as error:
            self.report({"ERROR"}, error_text(error))
            return {"CANCELLED"}
        model_head.apply_fit(obj, fit)
        texture = model_texture.head_texture_model(obj, model_head.MODEL_PATH_PROPERTY)
        textured = texture is not None and model_texture.fit_texture(obj, texture, target)
        self.report({"INFO"}, f"fitted '{target.name}': residual {fit.rms:.4g} {model.units} RMS"
                              + (", texture fitted" if textured else ""))
        return {"FINISHED"}


class FACEMORPH_OT_transfer_expression(ModelHeadOperator, bpy.types.Operator):
    """Give the active model head the expression of the other selected model head"""

    bl_idname = "facemorph.transfer_expression"
    bl_label = "Transfer Expression"
    needs_other = staticmethod(model_head.is_model_head)
    other_hint = "Select the source model head, then the target model head (active)"

    def execute(self, context):
        target, source = context.active_object, other_selected_mesh(context)
        if source[model_head.MODEL_PATH_PROPERTY] != target[model_head.MODEL_PATH_PROPERTY]:
            self.report({"ERROR"}, f"'{source.name}' and '{target.name}' use different models")
            return {"CANCELLED"}
        model = self.model_or_report(context)
        if model is None:
            return {"CANCELLED"}
        model_head.set_coefficients(target, model_head.EXPRESSION_PREFIX,
                                    model_head.coefficients(source, model_head.EXPRESSION_PREFIX))
        source_keys = source.data.shape_keys.key_blocks
        for name in [model_head.EXPRESSION_MEAN_KEY, *model.named_expressions]:
            if name in source_keys:
                model_head.set_key_value(target, name, source_keys[name].value)
        self.report({"INFO"}, f"'{target.name}' has the expression of '{source.name}'")
        return {"FINISHED"}


class FACEMORPH_OT_pack_model(ModelHeadOperator, bpy.types.Operator):
    """Pack the model head's model file into the .blend: the head works after the .blend moves without the file"""

    bl_idname = "facemorph.pack_model"
    bl_label = "Pack Model"

    def execute(self, context):
        obj = context.active_object
        path = obj[model_head.MODEL_PATH_PROPERTY]
        try:
            size = packed_model.pack_model_file(obj, path)
        except OSError as error:
            self.report({"ERROR"}, f"'{obj.name}': {error_text(error)}")
            return {"CANCELLED"}
        self.report({"INFO"}, f"'{obj.name}': model file {path} ({size / 1e6:.1f} MB) packed into the .blend "
                              "(saved with it; the head no longer needs the file)")
        return {"FINISHED"}


class FACEMORPH_PT_sliders(FacemorphPanel, bpy.types.Panel):
    bl_label = "Model Head"
    bl_parent_id = "FACEMORPH_PT_main"

    @classmethod
    def poll(cls, context):
        return model_head.is_model_head(context.active_object)

    def draw(self, context):
        obj = context.active_object
        layout = self.layout
        row = layout.row(align=True)
        row.operator("facemorph.random_face")
        row.operator("facemorph.reset_identity")
        row.operator("facemorph.remove_expression")
        row = layout.row(align=True)
        row.operator("facemorph.fit_to_selected")
        row.operator("facemorph.transfer_expression")
        packed = packed_model.packed_holder(obj) is not None
        layout.operator("facemorph.pack_model", text="Pack Model Again" if packed else "Pack Model",
                        icon="PACKAGE" if packed else "UGLYPACKAGE")
        for title, prefix in (("Identity", model_head.IDENTITY_PREFIX),
                              ("Expression", model_head.EXPRESSION_PREFIX)):
            keys = model_head.prefixed_keys(obj, prefix)
            if keys:
                column = layout.column(align=True)
                column.label(text=title)
                for key in keys:
                    column.prop(key, "value", text=key.name, slider=True)
        named = [key for key in obj.data.shape_keys.key_blocks
                 if key.name != "Basis" and not key.name.startswith((model_head.IDENTITY_PREFIX,
                                                                     model_head.EXPRESSION_PREFIX))]
        if named:
            column = layout.column(align=True)
            column.label(text="Named expressions")
            for key in named:
                column.prop(key, "value", text=key.name, slider=True)


CLASSES = (FACEMORPH_OT_random_face, FACEMORPH_OT_reset_identity, FACEMORPH_OT_remove_expression,
           FACEMORPH_OT_fit_to_selected, FACEMORPH_OT_transfer_expression, FACEMORPH_OT_pack_model,
           FACEMORPH_PT_sliders)
