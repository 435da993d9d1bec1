"""mfswarm repertoires: MAP-Elites archives of swarm controllers, their file format and tools.

``Repertoire`` is the repertoire file (see :mod:`repertoires.repertoire`); ``load_published``
converts the FFI 2020 published repertoire (:mod:`repertoires.published`).
"""

from typing import Any

from repertoires.repertoire import Repertoire, RepertoireError

__all__ = ["Repertoire", "RepertoireError", "load_published"]


def __getattr__(name: str) -> Any:
    # Lazy, so that ``python -m repertoires.published`` does not import itself twice.
    if name == "load_published":
        from repertoires.published import load_published

        return load_published
    raise AttributeError(f"module 'repertoires' has no attribute {name!r}")
