# The author's model.yaml in our key names (model.md section 6): unit mass, arm, gravity and coefficients.
mass: 1.0        # kg
arm_length: 1.0  # m
g: 1.0           # m/s^2
k_force: 1.0     # N/(rad/s)^2
k_torque: 1.0    # N m/(rad/s)^2
omega_min: 0.0   # rad/s
omega_max: 1.0   # rad/s, 2 x hover speed: not in the author's file, lets 'high' run unclipped
