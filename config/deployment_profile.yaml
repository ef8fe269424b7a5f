# A (t, L) deployment profile for the `deployment` law (ros_nodes/deployment.py):
#   tether simulate deployment --deploy-params config/deployment_profile.yaml
#   tether-controller --ros-args --params-file config/deployment_profile.yaml -p law:=deployment
# The table is the default stages profile written out: 8 m/s (the capsule's ejection speed)
# from 500 m, then a uniform deceleration of 0.02 m/s^2 to rest at 20 km (t = 2637.5 s).
# The law tracks L_ref(t) (linear in between) with v_reel = dL_ref/dt + k_L*(L_ref - L_dep),
# limited by v_pay and the stop taper sqrt(2*a_stop*(L_target - L_dep)).
tether_controller:
  ros__parameters:
    L_target: 20000.0     # m     stop here, then the longitudinal law (l_ref at this length)
    v_pay: 10.0           # m/s   upper limit of the table's rate
    a_stop: 0.02          # m/s^2 the stop taper
    k_L: 0.1              # 1/s   length-tracking gain
    profile_t: [0.0, 2237.5, 2277.5, 2317.5, 2357.5, 2397.5, 2437.5, 2477.5, 2517.5, 2557.5, 2597.5, 2637.5]
    profile_L: [500.0, 18400.0, 18704.0, 18976.0, 19216.0, 19424.0, 19600.0, 19744.0, 19856.0, 19936.0, 19984.0, 20000.0]
