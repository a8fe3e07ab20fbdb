# Crazyflie 2.1 (34.7 g, RPM and micro-SD decks) identified by quadcopter_env.real.identify.
# source: IMRCLab/crazyflie-data-collection commit 4d777a5aef86ec45fb957f70dddb5b7fec2dfbe5
# source:   system-id/data/cf21_bitcraze2021/cf2.1-stock-prop.csv
# source:   brushed_flights/data/jana00 jana01 jana02 jana03 jana04 jana05 jana06 jana20 jana23 jana24 jana25 (mass 34.7 g from brushed_flights/README.md)
# source:   I_zz/I_xx: quadcopter_env cf2x preset (Foerster 2015); arm_length: Bitcraze firmware ARM_LENGTH
# Identified but not QuadParams fields (for reference):
#   k_stand: 2.09813e-08 N/(rad/s)^2 (+- 2.33e-11)
#   drag_xy: 0.0144862 N/(m/s) (+- 0.0197)
#   drag_z: 0.0128763 N/(m/s) (+- 0.0114)
#   motor_delay_s: 0 s (+- 0.000891)
#   imu_delay_s: 0.005916 s (+- 0.00222)
#   imu_delay_yaw_s: 0 s (+- 0.00656)
#   rotor_inertia: 5.9825e-08 kg m^2 (+- 1.99e-08)
#   battery_resistance_stand_ohm: 0.217012 Ohm (+- 0.000792; the stand's own)
#   motor trims M1..M4: 0.94724, 0.96874, 0.94888, 0.98287
mass: 3.470000e-02
arm_length: 4.600000e-02
g: 9.810000e+00
k_force: 1.985843e-08  # +- 2.31e-10
k_torque: 1.058953e-10  # +- 2.98e-11
omega_min: 0.000000e+00
omega_max: 3.011119e+03  # +- 21.7
motor_tau_up_s: 6.013995e-02  # +- 0.0249
motor_tau_down_s: 1.101811e-01  # +- 0.0583
layout: x
inertia: [2.338986e-05, 2.510613e-05, 4.130086e-05]
pwm_curve: [4.199425e+02, 5.531770e+02, 4.360102e+01]  # w_rad_s = c0 + c1 V_m + c2 V_m^2, V_m = pwm/65535*vbat_V
battery:  # battery_voltage_v='sag' of action='pwm': unit +- spread (fit RMS)
  open_circuit_v: 3.875712e+00  # V +- 0.0713 (0.00696 V)
  resistance_ohm: 1.638924e-01  # Ohm +- 0.00677 (0.00239 V >0.5Hz)
  lag_s: 2.000000e-02  # s +- 0.00548 (0.00239 V >0.5Hz)
  charge_per_volt_c: 2.162284e+03  # A s/V +- 897 (0.00696 V)
  idle_current_a: 2.653808e-01  # A +- 0.00368 (0.0531 A)
  motor_current_a: 1.934090e-01  # A +- 0.0044 (0.0531 A)
  motor_current2_a: 7.978151e-01  # A +- 0.00431 (0.0531 A)
