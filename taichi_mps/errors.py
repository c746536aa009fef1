"""The exceptions the command line turns into one message and an exit status.

Every expected failure a user can cause derives from :class:`InputError` and is caught
once, in :func:`taichi_mps.app.cli.main`, for exit status 2 and a one-paragraph message.
"""


class InputError(Exception):
    """Bad input: a scene, a setting, an argument, a file or a resource that cannot be had.

    The message names the file (where there is one), the key and what is allowed."""


class SettingError(InputError, ValueError):
    """A setting out of its declared type, range or choices, or a forbidden combination.

    ``key`` is its dotted path (``numerics.preconditioner``); the message names it and what
    is allowed, and the scene loader puts the file name in front."""

    def __init__(self, key: str, message: str):
        super().__init__(message)
        self.key = key


class SceneError(InputError, ValueError):
    """An invalid scene: the message names the file, the key path and what is allowed."""


class UsageError(InputError):
    """Bad command-line arguments."""


class RunError(InputError):
    """A run that cannot start: existing output, a bad resume file, too little memory."""


class RenderError(InputError):
    """A renderer that cannot be had (e.g. GGUI forced without Vulkan)."""
