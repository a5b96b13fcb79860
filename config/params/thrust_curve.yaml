# Thrust curve of the prototype drone (paper: 1.05 kg, 18 N at full battery), newtons <->
# PX4 normalized thrust for the relay and fpr_sim's emulated PX4 alike; the model and its
# calibration (fpr_calibrate_thrust): docs/px4.md, "Hover-thrust calibration".
thrust_curve:
  # [N] thrust at the calibration point: the drone's weight in free hover, 1.05 kg * 9.80665 m/s^2.
  hover_thrust_n: 10.297
  # [-] PX4 normalized thrust at that hover, full battery (read it from PX4's hover thrust
  # estimator, MPC_THR_HOVER, after a free flight; re-calibrate per drone).
  hover_thrust_normalized: 0.5961
  # [-] curvature between normalized thrust and force as flown, in [0, 1]. Use the motors'
  # factor when PX4's THR_MDL_FAC is 0 (PX4's default), and 0 when PX4 linearises with
  # THR_MDL_FAC. 0.1 is a mild, typical residual for 5-inch-class props.
  mdl_fac: 0.1
  # Battery compensation (off: leave it to PX4's MC_BAT_SCALE_EN, never both). When on, a sagging
  # battery is modelled as effective signal u * V / battery_full_voltage_v.
  battery_compensation: false
  # [V] pack voltage at full charge and the lowest voltage compensated for (3S LiPo assumed).
  battery_full_voltage_v: 12.6
  battery_empty_voltage_v: 10.5
