"""Python access to the sono rig over its own shared memory (iceoryx2 0.10.0).

- :class:`sono_rig.Rig` (:mod:`sono_rig.rig`): subscribe to the robot state, frames (numpy,
  no copy), quality scores and scan status; send targets, commands, scan requests and scores
  of your own, checked first as the Rust clients check them (:mod:`sono_rig.checks`);
- :mod:`sono_rig._wire`: the wire messages as ctypes structures, generated from the Rust types
  (``sono-ipc layout --python``); :mod:`sono_rig.messages` checks them against ``sono-ipc
  layout``'s JSON;
- :mod:`sono_rig.can_bus`: a python-can interface (``interface="sono"``) on the shared-memory
  CAN buses, so python-can tools and python-canopen run on the simulated rig.
"""

from .rig import Rig

__all__ = ["Rig"]
