"""The one exception the package raises for a file it will not read."""


class FormatError(Exception):
    """A file that is not a valid `.sssf` file, or one larger than the
    reader was allowed to hold: `path` names the file, `reason` what is
    wrong; str() is both."""

    def __init__(self, path, reason):
        super().__init__(f"{path}: {reason}")
        self.path = path
        self.reason = reason


class TooLarge(FormatError):
    """A valid-looking file whose model would need more memory than
    `sssfactor.open(..., max_memory=)` allows (the same check as the
    command line's `--mem-budget`, made before anything is decompressed)."""
