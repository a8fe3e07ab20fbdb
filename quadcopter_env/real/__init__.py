"""Real Crazyflie 2.1 data: micro-SD log and thrust-stand readers, identification, held-out validation."""
