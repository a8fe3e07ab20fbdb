# Bitcraze Crazyflie 2.x in '+' layout (model.md section 6). SI units.
mass: 0.027          # kg, Bitcraze spec: 27 g takeoff weight
arm_length: 0.0397   # m, gym-pybullet-drones cf2p.urdf, props at +-0.0397 m
g: 9.81              # m/s^2
k_force: 2.8816e-8   # N/(rad/s)^2, cf2p.urdf kf = 3.16e-10 N/rpm^2 * (60/2pi)^2
k_torque: 7.2404e-10 # N m/(rad/s)^2, cf2p.urdf km = 7.94e-12 N m/rpm^2 * (60/2pi)^2
omega_min: 0.0       # rad/s
omega_max: 2273.8447088259204 # rad/s, sqrt(2.25) * hover speed (cf2p.urdf thrust-to-weight 2.25)
