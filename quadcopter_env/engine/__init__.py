"""The composition: an env's settings (:mod:`.settings`), one task and one actuator composed into the single,
serial and parallel kernels (:mod:`.simulator`), and the simulation both envs run (:mod:`.core`)."""
