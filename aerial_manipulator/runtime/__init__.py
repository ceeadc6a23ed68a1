"""The ROS runtime the executables stand on: executor, in-process bus, CDR codec, stamp
matching, parameters, diagnostics, message conversions, lockstep bookkeeping."""
