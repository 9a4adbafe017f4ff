"""What the artist sees around the operators: the sidebar's base panel, the menus, the
scene properties (made from the core's knob table), the add-on preferences, the
``poll()`` checks that say why a button is greyed out, the Register Scan queue's
status-bar progress and the progress lines of long commands.
"""

__all__ = ["menus", "panels", "polls", "preferences", "progress", "properties", "scan_queue"]
