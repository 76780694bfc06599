"""One link per device in a process: the nodes that name the same board share its connection.

Design: :data:`shared_links` (a :class:`SharedLinks`) maps each device, as a canonical URL
(``mock`` and ``mock://`` are one board), to one started :class:`~flowgraph_nodes.live.link.Link`
and the nodes holding it.  :func:`acquire` opens the link on first use and counts the holder;
:func:`release` drops a holder and closes the link with the last one.

Link options (:data:`~flowgraph_nodes.live.link.LINK_OPTIONS`: baud rate, flow control,
timeouts, ...) are part of asking: each holder states the options it cares about and leaves the
others unset.  A holder asking for an option another holder asked for with a different value
gets :class:`~flowgraph_nodes.live.errors.LinkOptionsConflict` naming both nodes and the
differing options, rather than silently riding on the first one's link; an option nobody asked
for yet is applied to the running link (:meth:`~flowgraph_nodes.live.link.Link.configure`), so
the result does not depend on which node was set up first.  Same options, or none: one link.

Examples
--------
>>> a = acquire("mock:doc-example", owner="a", ack_timeout=0.1)
>>> acquire("mock://doc-example", owner="b") is a          # an alias of the same board
True
>>> acquire("mock:doc-example", owner="c", ack_timeout=0.2)
Traceback (most recent call last):
...
flowgraph_nodes.live.errors.LinkOptionsConflict: device 'mock:doc-example': node 'c' asks for ack_timeout=0.2, \
but node 'a' already uses it with ack_timeout=0.1; nodes that share a device must ask for the same link options \
(or leave them unset)
>>> release(a, owner="b"); release(a, owner="a")
>>> "mock:doc-example" in shared_links, a.snapshot().state
(False, 'closed')
"""
from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator

from . import backends
from .errors import LinkOptionsConflict
from .link import LINK_OPTIONS, Link

__all__ = ["SharedLinks", "shared_links", "acquire", "release"]


@dataclass
class _Holder:
    owner: str
    options: dict[str, Any]


@dataclass
class _Share:
    device: str
    link: Link
    holders: list[_Holder] = field(default_factory=list)
    scene: str = ""                 # the simulated board's world it was opened with ('' none)

    def conflicts(self, options: dict[str, Any]) -> tuple[list[str], dict[str, Any], dict[str, Any]]:
        """The holders that asked for one of ``options`` with another value, what they asked, what differs."""
        owners: list[str] = []
        theirs: dict[str, Any] = {}
        for h in self.holders:
            differing = {k: v for k, v in h.options.items() if k in options and v != options[k]}
            if differing:
                owners.append(h.owner)
                theirs.update(differing)
        return owners, {k: options[k] for k in theirs}, theirs

    def asked(self) -> set[str]:
        return {k for h in self.holders for k in h.options}


class SharedLinks:
    """The shared links of a process by canonical device (see the module docstring); thread-safe.

    ``device in shared_links`` and ``shared_links[device]`` accept any spelling of a device.
    """

    def __init__(self, open_link: Callable[..., Link] = backends.open_link):
        self._open_link = open_link
        self._shares: dict[str, _Share] = {}
        self._lock = threading.Lock()

    def acquire(self, device: str, *, owner: str = "", scene: str | None = None, **options: Any) -> Link:
        """The shared link of ``device`` (started on first use); pair each call with :meth:`release`.

        ``owner`` names the holder (a node id) in errors; ``options`` are link options; ``scene`` the
        world a simulated board is started in (a scene file; every holder must name the same one).

        Raises
        ------
        TypeError
            For an option that is not a link option.
        LinkOptionsConflict
            When another holder asked for one of ``options`` with a different value.
        """
        unknown = sorted(set(options) - set(LINK_OPTIONS))
        if unknown:
            raise TypeError(f"not link options: {', '.join(unknown)} (options: {', '.join(LINK_OPTIONS)})")
        key = backends.canonical_device(device)
        scene = scene or ""
        with self._lock:
            share = self._shares.get(key)
            if share is None or share.link.snapshot().state == "closed":
                share = _Share(device, self._open_link(device, scene=scene or None, **options), scene=scene)
                self._shares[key] = share
            else:
                owners, ours, theirs = share.conflicts(options)
                if owners:
                    raise LinkOptionsConflict(device, owner, owners, ours, theirs)
                if scene != share.scene:
                    # a board's world is made when it starts: a holder cannot change it
                    first = share.holders[0].owner if share.holders else "?"
                    raise LinkOptionsConflict(device, owner, [first], {"scene": scene or None},
                                              {"scene": share.scene or None})
                new = {k: v for k, v in options.items() if k not in share.asked()}
                if new:
                    share.link.configure(**new)
            share.holders.append(_Holder(owner, dict(options)))
            return share.link

    def release(self, link: Link, *, owner: str = "") -> None:
        """Drop one hold on ``link`` (``owner``'s, else the latest); the last one closes the link."""
        with self._lock:
            key = next((k for k, s in self._shares.items() if s.link is link), None)
            if key is not None:
                holders = self._shares[key].holders
                mine = [i for i, h in enumerate(holders) if h.owner == owner]
                if holders:
                    del holders[mine[0] if mine else -1]
                if holders:
                    return
                del self._shares[key]
        link.close()

    def get(self, device: str) -> Link | None:
        """The shared link of ``device``, or None when nobody holds one."""
        with self._lock:
            share = self._shares.get(backends.canonical_device(device))
            return share.link if share is not None else None

    def holders(self, device: str) -> list[str]:
        """The owners holding ``device``'s link, in the order they acquired it."""
        with self._lock:
            share = self._shares.get(backends.canonical_device(device))
            return [h.owner for h in share.holders] if share is not None else []

    def __contains__(self, device: object) -> bool:
        return isinstance(device, str) and self.get(device) is not None

    def __getitem__(self, device: str) -> Link:
        link = self.get(device)
        if link is None:
            raise KeyError(device)
        return link

    def __iter__(self) -> Iterator[str]:
        with self._lock:
            return iter(list(self._shares))


#: the process's shared links (what the nodes use)
shared_links = SharedLinks()


def acquire(device: str, *, owner: str = "", scene: str | None = None, **options: Any) -> Link:
    """:meth:`SharedLinks.acquire` on :data:`shared_links`."""
    return shared_links.acquire(device, owner=owner, scene=scene, **options)


def release(link: Link, *, owner: str = "") -> None:
    """:meth:`SharedLinks.release` on :data:`shared_links`."""
    shared_links.release(link, owner=owner)
