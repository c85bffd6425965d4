# Where the simulated plate lies in the IRB 1200's base frame (m, deg; fixed-axis roll/pitch/yaw).
# Below and to the right of the base (0.25 m out, 0.23 m to the side, 0.35 m under the base plate),
# tilted 6.5 deg from face up and turned 218 deg about the vertical, so that the motion toward the
# plate comes from long levers (shoulder and base) instead of the elbow bending against the wrist,
# and every Table 4 case starts inside the joint speed limits. config/placement_search.json scores
# it and its 242 neighbours (cell/study/placement_search.py: Tests 1-3 and Test 3's spline run to
# the end, summed settling times): the grid's best feasible point settles 0.3 s sooner over the
# three tests (docs/simulation.md, "Where the plate is", with the margins the pose leaves, each
# printed by `cell table4 --json`).
# Test 4 starts 0.6 m to the side of the plate and keeps its own placement (config/scenarios/test4.yaml).
b_T_o: {xyz_m: [0.247, -0.226, -0.353], rpy_deg: [173.5, 2.3, 218.3]}
