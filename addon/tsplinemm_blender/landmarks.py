"""Landmark empties: hooks called by face.py's handlers (symmetric placement comes with
place_landmarks)."""


def landmarks_moved(objects):
    """Landmark empties whose transform changed (depsgraph handler)."""


def symmetry_setting_changed(face):
    """The face's 'Symmetric' landmark option changed."""
