"""The board's side: the Arduino sketch (``flowgraph_fw/``) and its emulator harness (``sim/``).

Installed as ``flowgraph_firmware`` (the package-dir mapping in ``pyproject.toml``, as ``nodes/``
installs as ``flowgraph_nodes``); only the Python parts are modules: ``flowgraph_firmware.sim``.
"""
