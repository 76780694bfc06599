"""``serial.*`` and ``sensor.*``: the live loop's wire protocol, the link to a board, back-ends by
URL, and the mock board."""

from flowgraph.cli import ParamOption

#: ``flowgraph run --device X``: the back-end of every serial node (``mock``, ``sim``, a port or URL).
DEVICE_OPTION = ParamOption("--device", "device", "DEVICE",
                            "set the 'device' param of every node that has one (mock, sim, /dev/ttyACM0, socket://...)")
