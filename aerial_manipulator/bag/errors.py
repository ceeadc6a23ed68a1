"""Bag errors: each names the bag, topic or option at fault, in one line fit for a terminal."""
from aerial_manipulator.errors import AerialManipulatorError


class BagError(AerialManipulatorError):
    """A bag cannot be written, read or played; the message says which and why."""
