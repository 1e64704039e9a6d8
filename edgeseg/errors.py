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


class ModelError(InputError):
    """A model file is not what the runtime expects: metadata missing, of another version or
    malformed, or a graph whose inputs/outputs disagree with its metadata. An ``InputError``: the
    model file is an input the user chose."""


class PlaneNotFoundError(InputError):
    """No plane with enough support that matches the camera-mount prior was found."""


class NoValidDepthError(InputError):
    """A frame has no usable depth (no return anywhere, or too few for surface normals).

    ``edgeseg eval`` skips such a frame and lists it in its report; elsewhere it is an error.
    """


def describe_array(array: object) -> str:
    """Return a short 'shape/dtype' description of an array-like for error messages."""
    shape = getattr(array, "shape", None)
    dtype = getattr(array, "dtype", None)
    if shape is None:
        return type(array).__name__
    return f"array of shape {tuple(shape)} and dtype {dtype}"


class ExportCheckError(EdgesegError):
    """An exported or compressed graph failed its check against its parent (nothing written)."""
