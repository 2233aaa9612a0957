# ci-mild: the mild perturbations of CI's dry run of a mission --
#
#   aeromanip sweep --example pick-and-place --sweep ci-mild --runs 200 --min-success 0.9
#
# Every object's true mass is drawn within +-10 % of the mass the mission declares (each object
# and run separately; the controller still uses the declared mass), and the ground turbulence is
# 1.5 times the mission's. The sweep's seed is the mission's simulator.seed; any run k flies
# again alone with `aeromanip run MISSION --sweep ci-mild --sweep-run k`.

sweep:
  runs: 200
  vary:
    load_mass_factor: {dist: uniform, low: 0.9, high: 1.1}   # true mass = declared x factor
    gust_force_std_factor: 1.5                              # gust std = the mission's x 1.5
