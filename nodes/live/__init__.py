"""``serial.*`` and ``sensor.*``: the live loop's wire protocol, the link to a board, back-ends by
URL, and the mock board.

Modules, from the wire up:

- :mod:`.protocol`: framing and parsing of ``firmware/PROTOCOL.md`` (pure functions);
- :mod:`.flow`: grbl's character counting (which command may go out now);
- :mod:`.link`: one connection to one board, its thread, its connection steps;
  :mod:`.snapshot`: the immutable view of a link that readers get; :mod:`.errors`: the exceptions;
- :mod:`.backends`: one opener picking a back-end by URL scheme (``mock://``, ``sim://`` by entry
  point, port paths, pyserial's URLs), extensible by plugins;
- :mod:`.sharing`: one link per device in a process, conflicting link options refused;
- :mod:`.mockboard` (the mock board on a pty), :mod:`.motion` (its axes), :mod:`.world` (its arm,
  contact and what its sensors see, shared with the emulator's sensor feeder), :mod:`.scene` (the
  world as a file: obstacles and warm targets; ``scene.load``), :mod:`.sensors` (the data-sheet
  models of the Sharp distance sensor and the MLX90614 thermometer);
- the nodes: :mod:`.serial_out` (``serial.out``) and :mod:`.sensor_in` (``sensor.in``).
"""

from flowgraph.cli import ParamOption

#: ``flowgraph run --device X``: the back-end of every serial node (``mock``, ``sim``, a port or URL).
DEVICE_OPTION = ParamOption("--device", "device", "DEVICE",
                            "set the 'device' param of every node that has one (mock, sim, /dev/ttyACM0, socket://...)")

#: ``flowgraph run --scene FILE``: the world (obstacles, warm targets) of every simulated board.
SCENE_OPTION = ParamOption("--scene", "scene", "FILE",
                           "set the 'scene' param of every node that has one: a simulated board's world (a scene file)",
                           path=True)

#: ``flowgraph run --home wait``: a board that just started gets no target until its axes are declared at home.
HOME_OPTION = ParamOption("--home", "home", "MODE",
                          "set the 'home' param of every node that has one: assume (a board that just started is at "
                          "home) or wait (no target until serial.out's declare_home)")
