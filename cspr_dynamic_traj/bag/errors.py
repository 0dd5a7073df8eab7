"""Errors raised by the bag subpackage."""


class BagError(ValueError):
    """A bag cannot be written or read; the message is one line naming the file."""
