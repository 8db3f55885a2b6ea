"""artiaug: few-shot generation of simulator-ready articulated objects."""

from artiaug.errors import ArtiaugError

__version__ = "0.1.0"

__all__ = ["ArtiaugError", "__version__"]
