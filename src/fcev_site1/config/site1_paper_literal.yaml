# Site-1 parameters (ROS 2 parameter file, node site1), paper_literal preset: the study's motor values, 4 x 2.5 kW peak (4 x 0.8 kW rated);
# a 1600 kg car cannot follow WLTC class 3 with them (about 49 kW peak at the wheels needed).
# Written by fcev_site1.site.site1_parameter_file; units in brackets, allowed range after ';'.
site1:
  ros__parameters:
    driver:
      vehicle_mass_kg: 1600.0  # [kg] nominal vehicle mass; a number in (0, 100000]
      rotational_mass_factor: 1.05  # [-] rotational mass factor delta; a number in [1, 3]
      rolling_resistance_coefficient: 0.01  # [-] rolling resistance coefficient f; a number in [0, 1]
      drag_coefficient: 0.35  # [-] aerodynamic drag coefficient C_d; a number in [0, 5]
      frontal_area_m2: 2.8  # [m^2] frontal area A; a number in (0, 50]
      air_density_kg_per_m3: 1.2  # [kg/m^3] air density rho; a number in (0, 10]
      gravity_m_per_s2: 9.81  # [m/s^2] gravitational acceleration g; a number in (0, 100]
      tyre_radius_m: 0.3  # [m] tyre radius r; a number in (0, 5]
      transmission_ratio: 1.0  # [-] transmission ratio i (motor to wheel); a number in (0, 100]
      transmission_efficiency: 0.92  # [-] transmission efficiency eta_t; a number in (0, 1]
      n_motors: 4  # [-] number of in-wheel motors; an integer in [1, 16]
      motor_peak_power_w: 2500.0  # [W] peak power of one motor (default 25 kW; paper_literal 2.5 kW); a number in (0, 1000000]
      motor_base_speed_rad_s: 80.0  # [rad/s] motor base speed; peak torque = motor_peak_power_w / base speed; a number in (0, 10000]
      motor_max_speed_rad_s: 150.0  # [rad/s] maximum motor speed (no drive torque beyond); a number in (0, 10000]
      brake_torque_limit_nm: 5000.0  # [N*m] largest braking demand (regeneration plus friction brakes) at the motor shafts; a number in (0, 1000000]
      kp_nm_per_mps: 300.0  # [N*m/(m/s)] proportional gain K_p; a number in [0, 1000000]
      ki_nm_per_m: 30.0  # [N*m/m] integral gain K_i; a number in [0, 1000000]
      standstill_speed_mps: 0.1  # [m/s] speed below which the car counts as standing; a number in [0, 5]
    ecu:
      soc_target: 0.6  # [-] battery SOC the correction holds; a number in (0, 1)
      soc_gain_w: 50000.0  # [W] SOC-holding gain k_soc, fuel cell power per unit SOC error; a number in [0, 10000000]
    fuel_cell:
      n_cells: 22  # [-] cells in series; 22 is the smallest stack reaching peak_power_w; an integer in [1, 1000]
      open_circuit_voltage_v: 1.037  # [V] cell open-circuit voltage E0 (study); a number in (0, 2]
      ohmic_resistance_ohm: 0.0003  # [ohm] cell ohmic resistance R (study); a number in (0, 1]
      activation_resistance_ohm: 0.0006  # [ohm] cell activation resistance R_a of the RC branch (study); a number in (0, 1]
      double_layer_capacitance_f: 3.0  # [F] cell double-layer capacitance C of the RC branch (study); a number in (0, 10000]
      rated_power_w: 6000.0  # [W] rated (continuous) stack power, upper bound of the ECU command (study); a number in (0, 1000000]
      peak_power_w: 6500.0  # [W] peak stack power; sets the current limit (study); a number in (0, 1000000]
      min_power_w: 300.0  # [W] minimum (idle) power while the system runs, 5 % of rated; a number in [0, 1000000]
      power_rate_limit_w_per_s: 1000.0  # [W/s] rate limit of the power command, up and down; a number in (0, 10000000]
      purge_fraction: 0.02  # [-] hydrogen vented by anode purges per reacted hydrogen; a number in [0, 1]
      h2_lower_heating_value_j_per_kg: 120000000.0  # [J/kg] lower heating value of hydrogen (the study's 1.2e5 kJ/kg); a number in (0, 1000000000]
      h2_molar_mass_kg_per_mol: 0.00201588  # [kg/mol] molar mass of H2; a number in (0, 1]
    battery:
      n_series: 100  # [-] cells in series (study); an integer in [1, 1000]
      n_parallel: 20  # [-] cells in parallel (study); an integer in [1, 1000]
      cell_capacity_ah: 2.3  # [A*h] cell capacity at reference_temperature_k (study); a number in (0, 1000]
      cell_radius_m: 0.013  # [m] cylindrical cell radius (study); a number in (0, 1]
      cell_height_m: 0.065  # [m] cylindrical cell height (study); a number in (0, 2]
      max_discharge_current_a: 500.0  # [A] pack discharge current limit (study); a number in (0, 100000]
      max_charge_current_a: -45.0  # [A] pack charge current limit, negative (study); a number in [-100000, 0)
      cell_resistance_ohm: 0.01  # [ohm] constant cell internal resistance (Tremblay 2009); a number in (0, 10]
      ocv_e0_v: 3.366  # [V] OCV curve constant E0 (Tremblay 2009); a number in (0, 10]
      ocv_polarization_v_per_ah: 0.0076  # [V/(A*h)] OCV curve polarisation constant K (Tremblay 2009); a number in [0, 10]
      ocv_exp_amplitude_v: 0.26422  # [V] OCV curve exponential-zone amplitude A (Tremblay 2009); a number in [0, 10]
      ocv_exp_rate_per_ah: 26.5487  # [1/(A*h)] OCV curve exponential-zone rate B (Tremblay 2009); a number in [0, 10000]
      capacity_temperature_coefficient_per_k: 0.005  # [1/K] linear capacity change per kelvin around reference_temperature_k; a number in [0, 0.1]
      reference_temperature_k: 298.15  # [K] reference temperature of the capacity law; a number in (0, 400]
      cell_density_kg_per_m3: 2200.0  # [kg/m^3] mean cell density (76 g per 26650 cell); a number in (0, 20000]
      cell_specific_heat_j_per_kg_k: 1100.0  # [J/(kg*K)] mean cell specific heat capacity (LiFePO4 cells: 1.0-1.2 kJ/(kg K)); a number in (0, 10000]
      heat_transfer_coefficient_w_per_m2_k: 15.0  # [W/(m^2*K)] convective heat transfer coefficient to ambient (weak forced air); a number in (0, 10000]
      initial_soc: 0.6  # [-] state of charge at t = 0; a number in (0, 1]
      soc_min: 0.05  # [-] no discharge at or below this SOC; a number in [0, 1]
      soc_max: 0.95  # [-] no charge at or above this SOC; a number in [0, 1]
    ambient_temperature_k: 298.15  # [K] ambient temperature; initial battery temperature; a number in [200, 400]
    drive_cycle: wltc_class3b  # [-] drive cycle: wltc_class3b or a CSV path (time s, speed km/h); non-empty string
