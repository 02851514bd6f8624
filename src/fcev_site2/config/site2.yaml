# Site-2 parameters (e-motors, vehicle, brake blending), ROS 2 parameter-file format.
# Read by fcev_site2.params.load_site2_params and by the site-2 node (--params-file).
# Values are the dataclass defaults (`default` preset). A file given to the loader
# overrides the chosen preset, explicit overrides come last. SI units.
site2:
  ros__parameters:
    # Longitudinal dynamics (docs/models.md, Vehicle)
    vehicle.mass_kg: 1600.0
    vehicle.transmission_ratio: 1.0
    vehicle.transmission_efficiency: 0.92
    vehicle.tyre_radius_m: 0.3
    vehicle.rolling_resistance: 0.01
    vehicle.drag_coefficient: 0.35
    vehicle.frontal_area_m2: 2.8
    vehicle.air_density_kg_m3: 1.2
    vehicle.rotational_mass_factor: 1.05
    vehicle.gravity_m_s2: 9.81
    vehicle.road_grade_rad: 0.0
    # Four in-wheel motors; power values per motor. paper_literal: 800 W / 2500 W.
    motor.n_motors: 4
    motor.rated_power_w: 8000.0
    motor.peak_power_w: 25000.0
    motor.base_speed_rad_s: 80.0
    motor.max_speed_rad_s: 150.0
    motor.rated_efficiency: 0.92
    motor.copper_loss_share: 0.6
    motor.iron_loss_share: 0.25
    motor.windage_loss_share: 0.05
    motor.efficiency_min: 0.5
    motor.efficiency_max: 0.97
    # Brake blending: regeneration limit (battery -45 A at 330-370 V plus the fuel
    # cell's power while it ramps down), low-speed fade, friction brake capacity
    brake.regen_power_max_w: 10000.0
    brake.regen_min_speed_m_s: 2.0
    brake.friction_max_force_n: 16000.0
