"""The one error of the export formats (its own module, so that the writers and
:mod:`icemelt.export.interop`, which calls them, import it without a loop)."""


class ExportError(ValueError):
    """An export format cannot be written as asked (message is one line)."""
