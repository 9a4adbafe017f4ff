"""A stand-in for ``UILayout`` that records what a panel or menu draws, to test ``draw()``."""


class RecordingLayout:
    """Records operator ids, property names, label texts and the labels' icons (``icons``:
    text -> icon); every sub-layout is itself."""

    def __init__(self):
        self.operators, self.props, self.labels, self.icons = [], [], [], {}

    def operator(self, idname, **_):
        self.operators.append(idname)
        return OperatorProperties()

    def prop(self, _data, name, **_):
        self.props.append(name)

    def label(self, text="", icon="NONE", **_):
        self.labels.append(text)
        self.icons[text] = icon

    def __getattr__(self, _name):
        return lambda *args, **kwargs: self


class OperatorProperties:
    """Accepts any operator property the panel sets."""


def draw(panel_class, context):
    """What ``panel_class.draw`` puts into a :class:`RecordingLayout`."""
    layout = RecordingLayout()
    panel_class.draw(type("Drawn", (), {"layout": layout})(), context)
    return layout
