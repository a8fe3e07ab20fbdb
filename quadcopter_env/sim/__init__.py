"""The compiled step's building blocks beside the physics: measurement (:mod:`.sensing`, :mod:`.sensors`), the
realism options (:mod:`.realism`), the random draws (:mod:`.draws`) and an episode's draws (:mod:`.episode`)."""
