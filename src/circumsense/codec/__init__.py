"""Pure codecs, below every layer that moves bytes: the firmware's wire protocol (:mod:`.wire`), the one
JSON form of a map update (:mod:`.jsonform`) and the binary form of recorded map updates
(:mod:`.recorded`).

Nothing here touches a port, a file or the simulator; ``io/`` (the serial reader) and ``sim/``
(the simulated Arduino) both build on it.
"""
