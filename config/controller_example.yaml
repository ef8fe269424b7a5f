# Parameters of the tether_controller node (ros_nodes/controller.py):
#   tether-controller --ros-args --params-file config/controller_example.yaml
#   ros2 run tether_sim controller --ros-args --params-file config/controller_example.yaml
# Values are the paper's optimum (k1/c1, k2/d1) = (-0.275, 101.08) for the `backswing` scenario
# with n = 20 beads: c1 = EA_T/l0 = 31500 / (20000/21) = 33.075 N/m, d1 = D_T/l0 = 2.625 N s/m.
# Integers are accepted for the double-valued parameters (k2: 265 means 265.0).
tether_controller:
  ros__parameters:
    law: longitudinal      # longitudinal | lateral | nonlinear | passive
    k1: -9.095625          # N/m      [-1e4, 1e4]   F = k1*(l_S - l_ref) + k2*dl_S
    k2: 265.335            # N s/m    [0, 1e5]
    k3: 0.0                # N/rad    lateral law: F = k3*theta_S + k4*dtheta_S
    k4: 0.0                # N s/rad
    ks: 0.0                # N/rad^2  nonlinear law: F = ks*theta_S^2
    tau: 1.0               # s        PT1 sensor filter time constant, (0, 100]
    f_min: -10000.0        # N        saturation, [-1e6, 0]
    f_max: 10000.0         # N        saturation, [0, 1e6]
    l_ref: 952.7851239945   # m        equilibrium length of segment 0 (the FMU's l_S_eq)
    use_sim_time: true     # follow the bridge's /clock
