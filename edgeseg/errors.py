"""Error types. One type per kind of mistake; all are ``ValueError`` subclasses.

The CLI turns every ``EdgesegError`` into one line on stderr and exit code 2 (a user
mistake); anything else is a failure and exits 1.
"""


class EdgesegError(ValueError):
    """Base of all errors a user can fix by changing their input or configuration."""


class InputError(EdgesegError):
    """Data handed to a function is not what it expects ("expected …, got …")."""


class ConfigError(EdgesegError):
    """A profile or scene YAML has an unknown key, a bad value or a bad combination."""


class PlaneNotFoundError(InputError):
    """No plane with enough support that matches the camera-mount prior was found."""


def describe_array(array: object) -> str:
    """Return a short 'shape/dtype' description of an array-like for error messages."""
    shape = getattr(array, "shape", None)
    dtype = getattr(array, "dtype", None)
    if shape is None:
        return type(array).__name__
    return f"array of shape {tuple(shape)} and dtype {dtype}"


class ExportCheckError(EdgesegError):
    """An exported or compressed graph failed its check against its parent (nothing written)."""
