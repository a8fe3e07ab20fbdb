"""Classical baselines: the paper's constant commands and the LQR controllers (:mod:`.lqr`), the geometric
tracking controller (:mod:`.geometric`)."""
