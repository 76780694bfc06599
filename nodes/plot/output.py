"""Figures and their files: one Agg canvas per figure, image formats, atomic writes, paths.

Design: matplotlib is imported only when a figure is made, and never through ``pyplot``.
:func:`new_figure` gives a :class:`matplotlib.figure.Figure` of its own on an Agg canvas, so the
plot nodes draw in any thread, with no screen and no global state.  :func:`save_figure` writes one
file per format, each rendered into a hidden temporary file in the target folder and renamed over
the old one, so a render that fails leaves the previous image intact (and no temporary file).

Paths: :func:`resolve_path` makes a node's ``path`` param relative to its graph file;
:func:`planned_files` is what :func:`save_figure` will write, for a node's output before its first
write.  A format suffix on a path is optional (``out/strain`` and ``out/strain.png`` are the same).
"""
from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any, Sequence

from flowgraph.atomic import atomic_path

if TYPE_CHECKING:  # typing only: importing matplotlib costs a few hundred ms
    from matplotlib.figure import Figure

__all__ = ["DPI", "new_figure", "save_figure", "check_formats", "resolve_path", "planned_files"]

DPI = 120


def new_figure(width: float, height: float) -> "Figure":
    """A Figure of its own on an Agg canvas (inches, constrained layout): pyplot is never involved."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def brief(value: Any) -> str:
    """A value's repr cut to 60 characters, for error messages about bad inputs."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def supported_formats() -> dict[str, str]:
    """Image formats matplotlib can write, by suffix (``{'png': 'Portable Network Graphics', ...}``)."""
    from matplotlib.backend_bases import FigureCanvasBase

    return FigureCanvasBase.get_supported_filetypes()


def check_formats(formats: Sequence[str] | str) -> list[str]:
    """Format names lower-cased, without dots or repeats; ValueError for none or an unknown one."""
    wanted = [formats] if isinstance(formats, str) else list(formats)
    out = [str(f).lower().lstrip(".") for f in wanted]
    if not out:
        raise ValueError("formats: give at least one image format, e.g. ['png', 'svg']")
    known = supported_formats()
    unknown = [f for f in out if f not in known]
    if unknown:
        raise ValueError(f"formats: unknown image format {unknown[0]!r} (supported: {', '.join(sorted(known))})")
    return list(dict.fromkeys(out))


def stem(path: str) -> str:
    """The path without a format suffix: 'out/strain.png' -> 'out/strain'; 'run.1' stays."""
    head, suffix = os.path.splitext(path)
    return head if suffix.lower().lstrip(".") in supported_formats() else path


def save_figure(fig: "Figure", path: str | os.PathLike[str], formats: Sequence[str] = ("png",)) -> list[str]:
    """Write a figure once per format, atomically; return the absolute paths written.

    ``path`` may carry a format suffix or not: ``out/strain`` and ``out/strain.png`` both give
    ``out/strain.png`` and ``out/strain.svg`` for ``formats=('png', 'svg')``.  Folders are created.
    Each file is rendered into a temporary file in the same folder and then renamed over the old
    one, so a render that fails leaves the previous image as it was (and no temporary file).

    Raises
    ------
    ValueError
        An unknown format (the message lists the supported ones).

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     fig = new_figure(2.0, 1.5)
    ...     [os.path.basename(p) for p in save_figure(fig, os.path.join(folder, "s.png"), ["png", "svg"])]
    ['s.png', 's.svg']
    """
    fmts = check_formats(formats)
    base = stem(os.path.abspath(os.path.expanduser(os.fspath(path))))
    folder = os.path.dirname(base)
    os.makedirs(folder, exist_ok=True)
    written = []
    for fmt in fmts:
        target = f"{base}.{fmt}"
        with atomic_path(target) as tmp, open(tmp, "wb") as fh:
            fig.savefig(fh, format=fmt, dpi=DPI)
        written.append(target)
    return written


def resolve_path(base_dir: str, path: str) -> str:
    """A node's ``path`` param as an absolute path (relative ones are relative to the graph file)."""
    return os.path.abspath(os.path.join(base_dir, os.path.expanduser(path)))


def planned_files(target: str, formats: list[str]) -> list[str]:
    """The files save_figure will write (the node's output before its first write)."""
    return [f"{stem(target)}.{f}" for f in formats]
