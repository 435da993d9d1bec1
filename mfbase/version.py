"""The installed mfswarm version: one answer for ``mfswarm --version``, the provenance that
repertoire files record and the session line of the ground station's audit log."""

from __future__ import annotations


def software_version() -> str:
    """The installed mfswarm version (``importlib.metadata``, e.g. ``"0.1.0"``); ``"unknown"``
    when running from a checkout that was never installed."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("mfswarm")
    except PackageNotFoundError:  # pragma: no cover - running from a bare checkout
        return "unknown"
