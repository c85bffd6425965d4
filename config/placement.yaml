# Where the simulated plate lies in the IRB 1200's base frame (m, deg; fixed-axis roll/pitch/yaw).
b_T_o: {xyz_m: [0.55, 0.0, 0.30], rpy_deg: [180, 0, 0]}
