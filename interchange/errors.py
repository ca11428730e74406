"""The error hierarchy: every message names the file (or joint) and what to do next.

The command line turns any of these into one line on stderr and exit status 2.
"""


class UsdInbetweenError(Exception):
    """Base class of every expected, user-facing error."""


class InputError(UsdInbetweenError, ValueError):
    """An input file or argument is unreadable, malformed or inconsistent."""


class RigMapError(UsdInbetweenError):
    """A rig cannot be mapped onto the LaFAN1 skeleton (or back)."""


class ModelError(UsdInbetweenError):
    """A model file is missing, corrupt, or does not follow the model contract."""


class AmbiguousInputError(InputError):
    """A file holds several candidates (Skeletons) and the user has to say which one."""
