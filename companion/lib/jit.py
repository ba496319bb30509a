"""numba, the optional compiler of the project's kernels (extra ``fast``), or None where it
is absent: the one place that imports it."""

from __future__ import annotations

try:  # optional: pip install 'quadswarm[fast]'
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None  # type: ignore[assignment]

__all__ = ["numba"]
