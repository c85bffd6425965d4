# Where the simulated plate lies in the IRB 1200's base frame (m, deg; fixed-axis roll/pitch/yaw).
# Face up on a table 0.30 m below the robot's base plate (the arm on a pedestal), turned 60 deg
# about the vertical: chosen by a search over placements for the largest margin to the joint
# limits and singularities along all four Table 3 camera paths (docs/simulation.md).
b_T_o: {xyz_m: [0.45, 0.10, -0.30], rpy_deg: [180, 0, 60]}
