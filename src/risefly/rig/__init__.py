"""Running risefly controllers on a real rig: wire protocol, transports, emulator, real-time loop, log.

``risefly rig emulate`` serves the protocol (:mod:`risefly.rig.protocol`) from an emulated device;
``risefly rig run`` closes the loop in real time (:mod:`risefly.rig.loop`); ``risefly rig replay``
re-runs a crash-safe log (:mod:`risefly.rig.log`). The ``[rig]`` table of a scenario configures
all three (:mod:`risefly.rig.config`).
"""
