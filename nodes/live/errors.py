"""The live package's errors: one hierarchy under :class:`LinkError`.

Design: every failure a caller of the link, of a back-end or of the shared-link registry can
act on has its own class, so a node can catch ``LinkError`` for "this board is unusable now"
and a test can name the exact cause.  Messages quote the device and, where there is one, the
expected form (as pyserial's do).

::

    LinkError                   the link cannot do what was asked (not connected, closed, ...)
    +-- VersionMismatch         the board speaks another protocol version (final)
    +-- BackendError            a back-end cannot open this device (missing tool, failed plugin)
    |   +-- UnknownScheme       no back-end for the URL's scheme (lists the known ones)
    +-- LinkOptionsConflict     two nodes ask for one device with different link options
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

__all__ = ["LinkError", "VersionMismatch", "BackendError", "UnknownScheme", "LinkOptionsConflict"]


class LinkError(RuntimeError):
    """The link cannot do what was asked (not connected, closed, device unusable)."""


class VersionMismatch(LinkError):
    """The board speaks another protocol version; the host refuses to continue."""


class BackendError(LinkError):
    """A back-end cannot open this device: a missing tool, a plugin that failed to import, ..."""


class UnknownScheme(BackendError):
    """No back-end is registered for a device URL's scheme.

    >>> str(UnknownScheme("usb://1", "usb", ["mock", "sim"]))
    "device 'usb://1': no back-end for the scheme 'usb://'; known: mock://, sim://, or a port path (/dev/ttyACM0, COM3)"
    """

    def __init__(self, device: str, scheme: str, known: Sequence[str]):
        listed = ", ".join(f"{s}://" for s in known)
        super().__init__(f"device {device!r}: no back-end for the scheme {scheme + '://'!r}; known: {listed}, "
                         f"or a port path (/dev/ttyACM0, COM3)")
        self.device, self.scheme, self.known = device, scheme, tuple(known)

    def __reduce__(self) -> tuple[Any, ...]:      # picklable, as exceptions crossing processes must be
        return type(self), (self.device, self.scheme, self.known)


class LinkOptionsConflict(LinkError):
    """Two nodes ask for the same device with different link options.

    ``ours`` and ``theirs`` map each differing option to the value that side asked for;
    ``owners`` are the nodes that already hold the link.

    >>> print(LinkOptionsConflict("mock", "b", ["a"], {"ack_timeout": 0.1}, {"ack_timeout": 0.25}))
    device 'mock': node 'b' asks for ack_timeout=0.1, but node 'a' already uses it with ack_timeout=0.25; \
nodes that share a device must ask for the same link options (or leave them unset)
    """

    def __init__(self, device: str, owner: str, owners: Sequence[str], ours: Mapping[str, Any],
                 theirs: Mapping[str, Any]):
        def show(opts: Mapping[str, Any]) -> str:
            return ", ".join(f"{k}={v!r}" for k, v in sorted(opts.items()))
        who = ", ".join(repr(o) for o in owners) or "another user"
        super().__init__(f"device {device!r}: node {owner!r} asks for {show(ours)}, but node{'s' if len(owners) > 1 else ''} "
                         f"{who} already use{'' if len(owners) > 1 else 's'} it with {show(theirs)}; nodes that share "
                         f"a device must ask for the same link options (or leave them unset)")
        self.device, self.owner, self.owners = device, owner, tuple(owners)
        self.ours, self.theirs = dict(ours), dict(theirs)

    def __reduce__(self) -> tuple[Any, ...]:
        return type(self), (self.device, self.owner, self.owners, self.ours, self.theirs)
