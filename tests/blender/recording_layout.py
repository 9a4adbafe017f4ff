"""A stand-in for ``UILayout`` that records what a panel or menu draws, to test ``draw()``."""


class RecordingLayout:
    """Records operator ids, property names, label texts and the labels' icons (``icons``:
    text -> icon), and the properties drawn greyed out (``inactive``: in a layout whose
    ``active`` is False, or inside one); every sub-layout records into its parent's lists."""

    def __init__(self, parent=None):
        if parent is None:
            self.operators, self.props, self.labels, self.icons, self.inactive = [], [], [], {}, []
        else:
            self.operators, self.props, self.labels = parent.operators, parent.props, parent.labels
            self.icons, self.inactive = parent.icons, parent.inactive
        self.parent, self.active = parent, True

    def drawn_active(self):
        """Whether what this layout draws is active: it and every layout around it."""
        return self.active and (self.parent is None or self.parent.drawn_active())

    def operator(self, idname, **_):
        self.operators.append(idname)
        return OperatorProperties()

    def prop(self, _data, name, **_):
        self.props.append(name)
        if not self.drawn_active():
            self.inactive.append(name)

    def label(self, text="", icon="NONE", **_):
        self.labels.append(text)
        self.icons[text] = icon

    def __getattr__(self, _name):
        return lambda *args, **kwargs: RecordingLayout(self)


class OperatorProperties:
    """Accepts any operator property the panel sets."""


def draw(panel_class, context):
    """What ``panel_class.draw`` puts into a :class:`RecordingLayout`."""
    layout = RecordingLayout()
    panel_class.draw(type("Drawn", (), {"layout": layout})(), context)
    return layout
