"""Drawing and recording: frames (:mod:`.render`), one episode as arrays (:mod:`.trajectory`), Rerun replays
(:mod:`.replay`) and the wrappers that record them (:mod:`.record_replay`)."""
