"""Python access to the sono rig over its own shared memory (iceoryx2 0.10.0).

- :mod:`sono_rig.messages`: the wire messages as ctypes structures, checked against the Rust
  layout (``sono-ipc layout | python -m sono_rig.messages``);
- :mod:`sono_rig.ipc`: a namespace's iceoryx2 node and its services, opened with the same
  settings as the Rust processes;
- :mod:`sono_rig.can_bus`: a python-can interface (``interface="sono"``) on the shared-memory
  CAN buses, so python-can tools and python-canopen run on the simulated rig.
"""
