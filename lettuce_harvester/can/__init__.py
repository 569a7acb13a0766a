"""CAN link to the crawler actuator ECU.

``config/harvester.dbc`` defines the frames (``protocol``: encode/decode, AUTOSAR E2E profile 2
alive counter + CRC8, typed rejections). ``bridge.CanBridge`` is the deterministic core that turns
discrete track commands into cyclic frames and watches the ECU's status; it is stepped with an
injected clock (``tick(now_s)``), so the simulator can run it faster than real time, and
``runner.RealTimeRunner`` drives it on hardware. ``watchdog`` holds the timeout / e-stop logic,
``bus`` opens python-can buses from parameters and reconnects with back-off, ``ecu_emulator``
is the actuator ECU the simulator uses as its hardware, ``faults`` injects bus faults in tests,
``config`` holds the parameter schema of ``config/can_bridge.yaml``.
"""
