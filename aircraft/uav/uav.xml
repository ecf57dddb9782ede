<?xml version="1.0"?>
<!--
  flightsim "uav": an Aerosonde-class fixed-wing UAV (11 kg, 2.9 m span, pusher
  propeller, cruise 20-25 m/s) for JSBSim.

  Source of every aerodynamic, mass and propulsion figure unless noted:
    R. W. Beard and T. W. McLain, "Small Unmanned Aircraft: Theory and Practice",
    Princeton University Press, 2012, appendix E (Aerosonde UAV), as revised by
    the book's supplement (uavbook.byu.edu, 2019: mass 11.0 kg, revised
    longitudinal and lateral coefficients, motor and propeller model).

  Deviations from the source, and why:
    * Stall blending angle alpha0 = 0.26 rad (15 deg) instead of 0.47 rad. With
      the book's C_L_alpha = 5.61 the book's alpha0 puts C_L,max near 2.7 and the
      stall near 10.5 m/s, far above what an unflapped thin UAV section reaches.
      With 15 deg the lift curve peaks near C_L = 1.3 at about 13.5 deg, giving a
      1-g stall near 14 m/s.
    * Drag: the book's parasitic-plus-induced polar C_D = C_D_p + C_L^2/(pi e AR)
      with C_D_p = 0.043 (the book's C_D_0), blended past stall into the
      Newtonian flat-plate value 2 |sin alpha|^3 that matches the book's
      post-stall lift term 2 sin^2(alpha) cos(alpha).
    * C_n_p = -0.069 (the sign of the book's revised table is printed both ways in
      circulation; adverse yaw from roll rate, C_n_p ~ -C_L/8, is negative).
    * Body axes follow JSBSim: forces LIFT/DRAG/SIDE in wind axes, moments about
      the aerodynamic reference point, placed at the CG because the book's moment
      coefficients are about the CG.

  Control sign conventions (as JSBSim's): fcs/elevator-cmd-norm > 0 pitches the
  nose down, fcs/aileron-cmd-norm > 0 rolls right, fcs/rudder-cmd-norm > 0 yaws
  right. The surface positions fcs/*-pos-rad carry the book's signs (delta_r > 0
  yaws left, hence the negative rudder gain).
-->
<fdm_config name="uav" version="2.0" release="BETA">

  <fileheader>
    <author> flightsim </author>
    <description> Aerosonde-class UAV after Beard and McLain (2012), appendix E </description>
    <reference refID="BeardMcLain2012"
               author="R. W. Beard and T. W. McLain"
               title="Small Unmanned Aircraft: Theory and Practice, appendix E and supplement"
               date="2012"/>
  </fileheader>

  <metrics>
    <wingarea unit="M2"> 0.55 </wingarea>
    <wingspan unit="M"> 2.8956 </wingspan>
    <chord unit="M"> 0.18994 </chord>
    <htailarea unit="M2"> 0.11 </htailarea>
    <htailarm unit="M"> 1.0 </htailarm>
    <vtailarea unit="M2"> 0.06 </vtailarea>
    <vtailarm unit="M"> 1.0 </vtailarm>
    <location name="AERORP" unit="M"> <x> 0.0 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
    <location name="EYEPOINT" unit="M"> <x> -0.5 </x> <y> 0.0 </y> <z> 0.05 </z> </location>
    <location name="VRP" unit="M"> <x> 0.0 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
  </metrics>

  <mass_balance>
    <ixx unit="KG*M2"> 0.8244 </ixx>
    <iyy unit="KG*M2"> 1.135 </iyy>
    <izz unit="KG*M2"> 1.759 </izz>
    <ixz unit="KG*M2"> 0.1204 </ixz>
    <emptywt unit="KG"> 11.0 </emptywt>
    <location name="CG" unit="M"> <x> 0.0 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
    <!-- Airframe mismatch (flightsim.flight.weather.Mismatch.mass_scale): the vehicle sets
         this point mass at the CG to (mass_scale - 1) x the empty weight through
         inertia/pointmass-weight-lbs[0]; nominally empty. It moves neither the CG nor
         the inertia tensor. -->
    <pointmass name="mismatch">
      <weight unit="KG"> 0.0 </weight>
      <location unit="M"> <x> 0.0 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
    </pointmass>
  </mass_balance>

  <!-- Belly skids and wing-tip bumpers: the Aerosonde is car-top launched and
       belly-landed, so it has no wheels. They only matter on the ground, where a
       flight run ends anyway. -->
  <ground_reactions>
    <contact type="STRUCTURE" name="NOSE_SKID">
      <location unit="M"> <x> -0.70 </x> <y> 0.0 </y> <z> -0.20 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <spring_coeff unit="N/M"> 3000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 300 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="TAIL_SKID">
      <location unit="M"> <x> 1.20 </x> <y> 0.0 </y> <z> -0.15 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <spring_coeff unit="N/M"> 3000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 300 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="LEFT_TIP">
      <location unit="M"> <x> 0.0 </x> <y> -1.45 </y> <z> 0.0 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <spring_coeff unit="N/M"> 3000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 300 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="RIGHT_TIP">
      <location unit="M"> <x> 0.0 </x> <y> 1.45 </y> <z> 0.0 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <spring_coeff unit="N/M"> 3000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 300 </damping_coeff>
    </contact>
  </ground_reactions>

  <!-- Motor and propeller: the algebraic model of Beard and McLain's propulsion
       supplement (2nd ed. eqs. 4.19-4.21): a 12-cell pack (V_max = 44.4 V) drives a
       145 rpm/V brushless motor (K_V = K_Q = 0.0658572 V s/rad, R = 0.042 ohm,
       i0 = 1.5 A) turning a 20-inch pusher propeller with
         C_T(J) = -0.1079 J^2 - 0.06044 J + 0.09357,
         C_Q(J) = -0.01664 J^2 + 0.004970 J + 0.005230.
       The shaft speed Omega solves the motor/propeller torque balance
         a Omega^2 + b Omega + c = 0,
         a = rho D^5 C_Q0 / (4 pi^2),
         b = rho D^4 C_Q1 V_a / (2 pi) + K_Q K_V / R,
         c = rho D^3 C_Q2 V_a^2 - K_Q V_in / R + K_Q i0,   V_in = V_max throttle,
       and the thrust is
         T = rho D^4 C_T0 Omega^2/(4 pi^2) + rho D^3 C_T1 V_a Omega/(2 pi) + rho D^2 C_T2 V_a^2.
       The model is algebraic (no rotor inertia), as in the book; it is applied
       as an external body force on the thrust line through the CG, with the
       propeller's reaction torque about the roll axis. At 22 m/s and full
       throttle it gives Omega = 655 rad/s, 43 N and 1.3 kW, the rating of the
       Aerosonde's own 24 cc engine. The constants below are the products of
       the figures above (D = 0.508 m). -->
  <!-- Airframe mismatch against the nominal model (flightsim.flight.weather.Mismatch):
       factors on the whole drag force and on the propeller thrust, 1 nominally; the
       vehicle writes them after every reset. mismatch/mass-scale is the record of the
       mass factor, which acts through the "mismatch" point mass (mass_balance). -->
  <system name="uav mismatch">
    <property value="1.0"> mismatch/mass-scale </property>
    <property value="1.0"> mismatch/drag-scale </property>
    <property value="1.0"> mismatch/thrust-scale </property>
  </system>

  <system name="uav propulsion">
    <channel name="Motor">
      <fcs_function name="propulsion/uav/va-mps">
        <function> <product> <property> velocities/vt-fps </property> <value> 0.3048 </value> </product> </function>
      </fcs_function>
      <fcs_function name="propulsion/uav/rho-kgm3">
        <function> <product> <property> atmosphere/rho-slugs_ft3 </property> <value> 515.3788 </value> </product> </function>
      </fcs_function>
      <fcs_function name="propulsion/uav/vin-v">
        <function> <product> <property> fcs/throttle-pos-norm </property> <value> 44.4 </value> </product> </function>
      </fcs_function>
      <fcs_function name="propulsion/uav/a">
        <function> <product> <property> propulsion/uav/rho-kgm3 </property> <value> 4.481883e-6 </value> </product> </function>
      </fcs_function>
      <fcs_function name="propulsion/uav/b">
        <function>
          <sum>
            <product> <property> propulsion/uav/rho-kgm3 </property> <property> propulsion/uav/va-mps </property> <value> 5.26794e-5 </value> </product>
            <value> 0.1032660 </value>
          </sum>
        </function>
      </fcs_function>
      <fcs_function name="propulsion/uav/c">
        <function>
          <sum>
            <product> <property> propulsion/uav/rho-kgm3 </property> <property> propulsion/uav/va-mps </property> <property> propulsion/uav/va-mps </property> <value> -2.181446e-3 </value> </product>
            <product> <property> propulsion/uav/vin-v </property> <value> -1.568029 </value> </product>
            <value> 0.0987858 </value>
          </sum>
        </function>
      </fcs_function>
      <fcs_function name="propulsion/uav/omega-rad_sec">
        <function>
          <quotient>
            <difference>
              <pow>
                <max> <value> 0.0 </value>
                  <difference>
                    <product> <property> propulsion/uav/b </property> <property> propulsion/uav/b </property> </product>
                    <product> <value> 4.0 </value> <property> propulsion/uav/a </property> <property> propulsion/uav/c </property> </product>
                  </difference>
                </max>
                <value> 0.5 </value>
              </pow>
              <property> propulsion/uav/b </property>
            </difference>
            <product> <value> 2.0 </value> <property> propulsion/uav/a </property> </product>
          </quotient>
        </function>
      </fcs_function>
      <fcs_function name="propulsion/uav/thrust-lbs">
        <function>
          <product>
            <property> propulsion/uav/rho-kgm3 </property>
            <value> 0.2248089 </value>  <!-- N to lbf -->
            <sum>
              <product> <value> 1.578453e-4 </value> <property> propulsion/uav/omega-rad_sec </property> <property> propulsion/uav/omega-rad_sec </property> </product>
              <product> <value> -1.261060e-3 </value> <property> propulsion/uav/va-mps </property> <property> propulsion/uav/omega-rad_sec </property> </product>
              <product> <value> -0.0278451 </value> <property> propulsion/uav/va-mps </property> <property> propulsion/uav/va-mps </property> </product>
            </sum>
            <property> mismatch/thrust-scale </property>
          </product>
        </function>
      </fcs_function>
      <!-- Reaction torque of the motor, K_Q ((V_in - K_V Omega)/R - i0), in lbf ft. -->
      <fcs_function name="propulsion/uav/torque-lbsft">
        <function>
          <product>
            <value> 0.7375621 </value>  <!-- N m to lbf ft -->
            <difference>
              <product> <value> 1.568029 </value>
                <difference> <property> propulsion/uav/vin-v </property>
                  <product> <value> 0.0658572 </value> <property> propulsion/uav/omega-rad_sec </property> </product>
                </difference>
              </product>
              <value> 0.0987858 </value>
            </difference>
          </product>
        </function>
      </fcs_function>
    </channel>
  </system>

  <system file="flightsim_autopilot"/>

  <flight_control name="uav FCS">
    <channel name="Pitch">
      <actuator name="Elevator servo">
        <input> fcs/elevator-cmd-norm </input>
        <rate_limit> 4.0 </rate_limit>
        <clipto> <min> -1.0 </min> <max> 1.0 </max> </clipto>
        <output> fcs/elevator-pos-norm </output>
      </actuator>
      <pure_gain name="Elevator deflection">
        <input> fcs/elevator-pos-norm </input>
        <gain> 0.4363 </gain>  <!-- +/-25 deg -->
        <output> fcs/elevator-pos-rad </output>
      </pure_gain>
    </channel>
    <channel name="Roll">
      <actuator name="Aileron servo">
        <input> fcs/aileron-cmd-norm </input>
        <rate_limit> 4.0 </rate_limit>
        <clipto> <min> -1.0 </min> <max> 1.0 </max> </clipto>
        <output> fcs/aileron-pos-norm </output>
      </actuator>
      <pure_gain name="Aileron deflection">
        <input> fcs/aileron-pos-norm </input>
        <gain> 0.3491 </gain>  <!-- +/-20 deg -->
        <output> fcs/aileron-pos-rad </output>
      </pure_gain>
    </channel>
    <channel name="Yaw">
      <actuator name="Rudder servo">
        <input> fcs/rudder-cmd-norm </input>
        <rate_limit> 4.0 </rate_limit>
        <clipto> <min> -1.0 </min> <max> 1.0 </max> </clipto>
        <output> fcs/rudder-pos-norm </output>
      </actuator>
      <pure_gain name="Rudder deflection">
        <input> fcs/rudder-pos-norm </input>
        <gain> -0.3491 </gain>  <!-- +/-20 deg, book sign: delta_r > 0 yaws left -->
        <output> fcs/rudder-pos-rad </output>
      </pure_gain>
    </channel>
    <channel name="Throttle">
      <pure_gain name="Throttle">
        <input> fcs/throttle-cmd-norm </input>
        <gain> 1.0 </gain>
        <clipto> <min> 0.0 </min> <max> 1.0 </max> </clipto>
        <output> fcs/throttle-pos-norm </output>
      </pure_gain>
    </channel>
  </flight_control>

  <aerodynamics>
    <!-- Stall blending function sigma(alpha) of the book (eq. 4.10), M = 50. -->
    <function name="aero/uav/sigma">
      <quotient>
        <sum>
          <value> 1.0 </value>
          <exp> <product> <value> -50.0 </value> <difference> <property> aero/alpha-rad </property> <value> 0.26 </value> </difference> </product> </exp>
          <exp> <product> <value> 50.0 </value> <sum> <property> aero/alpha-rad </property> <value> 0.26 </value> </sum> </product> </exp>
        </sum>
        <product>
          <sum> <value> 1.0 </value>
            <exp> <product> <value> -50.0 </value> <difference> <property> aero/alpha-rad </property> <value> 0.26 </value> </difference> </product> </exp>
          </sum>
          <sum> <value> 1.0 </value>
            <exp> <product> <value> 50.0 </value> <sum> <property> aero/alpha-rad </property> <value> 0.26 </value> </sum> </product> </exp>
          </sum>
        </product>
      </quotient>
    </function>
    <!-- Attached-flow lift C_L0 + C_L_alpha alpha, C_L0 = 0.23, C_L_alpha = 5.61. -->
    <function name="aero/uav/CL-linear">
      <sum> <value> 0.23 </value> <product> <value> 5.61 </value> <property> aero/alpha-rad </property> </product> </sum>
    </function>

    <axis name="LIFT">
      <function name="aero/force/uav/lift-alpha">
        <description> Lift due to alpha with stall (book eq. 4.9) </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <sum>
            <product>
              <difference> <value> 1.0 </value> <property> aero/uav/sigma </property> </difference>
              <property> aero/uav/CL-linear </property>
            </product>
            <product>
              <property> aero/uav/sigma </property>
              <value> 2.0 </value>
              <sign> <property> aero/alpha-rad </property> </sign>
              <pow> <sin> <property> aero/alpha-rad </property> </sin> <value> 2.0 </value> </pow>
              <cos> <property> aero/alpha-rad </property> </cos>
            </product>
          </sum>
        </product>
      </function>
      <function name="aero/force/uav/lift-q">
        <description> Lift due to pitch rate, C_L_q = 7.95 </description>
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> aero/ci2vel </property> <property> velocities/q-aero-rad_sec </property>
          <value> 7.95 </value>
        </product>
      </function>
      <function name="aero/force/uav/lift-de">
        <description> Lift due to elevator, C_L_delta_e = 0.13 </description>
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> fcs/elevator-pos-rad </property> <value> 0.13 </value>
        </product>
      </function>
    </axis>

    <axis name="DRAG">
      <function name="aero/force/uav/drag-polar">
        <description> Parasitic plus induced drag, blended into flat-plate drag past stall; e = 0.9, AR = b^2/S = 15.24 </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <sum>
            <value> 0.043 </value>
            <product>
              <difference> <value> 1.0 </value> <property> aero/uav/sigma </property> </difference>
              <quotient>
                <pow> <property> aero/uav/CL-linear </property> <value> 2.0 </value> </pow>
                <value> 43.10 </value>  <!-- pi e AR -->
              </quotient>
            </product>
            <product>
              <property> aero/uav/sigma </property>
              <value> 2.0 </value>
              <abs> <pow> <sin> <property> aero/alpha-rad </property> </sin> <value> 3.0 </value> </pow> </abs>
            </product>
          </sum>
          <property> mismatch/drag-scale </property>
        </product>
      </function>
      <function name="aero/force/uav/drag-de">
        <description> Drag due to elevator, C_D_delta_e = 0.0135 </description>
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <abs> <property> fcs/elevator-pos-rad </property> </abs> <value> 0.0135 </value>
          <property> mismatch/drag-scale </property>
        </product>
      </function>
    </axis>

    <axis name="SIDE">
      <function name="aero/force/uav/side">
        <description> C_Y_beta = -0.98, C_Y_delta_a = 0.075, C_Y_delta_r = 0.19 </description>
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <sum>
            <product> <value> -0.98 </value> <property> aero/beta-rad </property> </product>
            <product> <value> 0.075 </value> <property> fcs/aileron-pos-rad </property> </product>
            <product> <value> 0.19 </value> <property> fcs/rudder-pos-rad </property> </product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="ROLL">
      <function name="aero/moment/uav/roll">
        <description> C_l_beta = -0.13, C_l_p = -0.51, C_l_r = 0.25, C_l_delta_a = 0.17, C_l_delta_r = 0.0024 </description>
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property> <property> metrics/bw-ft </property>
          <sum>
            <product> <value> -0.13 </value> <property> aero/beta-rad </property> </product>
            <product> <value> -0.51 </value> <property> aero/bi2vel </property> <property> velocities/p-aero-rad_sec </property> </product>
            <product> <value> 0.25 </value> <property> aero/bi2vel </property> <property> velocities/r-aero-rad_sec </property> </product>
            <product> <value> 0.17 </value> <property> fcs/aileron-pos-rad </property> </product>
            <product> <value> 0.0024 </value> <property> fcs/rudder-pos-rad </property> </product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="PITCH">
      <function name="aero/moment/uav/pitch">
        <description> C_m0 = 0.0135, C_m_alpha = -2.74, C_m_q = -38.21, C_m_delta_e = -0.99 </description>
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property> <property> metrics/cbarw-ft </property>
          <sum>
            <value> 0.0135 </value>
            <product> <value> -2.74 </value> <property> aero/alpha-rad </property> </product>
            <product> <value> -38.21 </value> <property> aero/ci2vel </property> <property> velocities/q-aero-rad_sec </property> </product>
            <product> <value> -0.99 </value> <property> fcs/elevator-pos-rad </property> </product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="YAW">
      <function name="aero/moment/uav/yaw">
        <description> C_n_beta = 0.073, C_n_p = -0.069, C_n_r = -0.095, C_n_delta_a = -0.011, C_n_delta_r = -0.069 </description>
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property> <property> metrics/bw-ft </property>
          <sum>
            <product> <value> 0.073 </value> <property> aero/beta-rad </property> </product>
            <product> <value> -0.069 </value> <property> aero/bi2vel </property> <property> velocities/p-aero-rad_sec </property> </product>
            <product> <value> -0.095 </value> <property> aero/bi2vel </property> <property> velocities/r-aero-rad_sec </property> </product>
            <product> <value> -0.011 </value> <property> fcs/aileron-pos-rad </property> </product>
            <product> <value> -0.069 </value> <property> fcs/rudder-pos-rad </property> </product>
          </sum>
        </product>
      </function>
    </axis>
  </aerodynamics>

  <external_reactions>
    <force name="propeller-thrust" frame="BODY" unit="LBS">
      <function> <property> propulsion/uav/thrust-lbs </property> </function>
      <location unit="M"> <x> 0.0 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
      <direction> <x> 1.0 </x> <y> 0.0 </y> <z> 0.0 </z> </direction>
    </force>
    <moment name="propeller-torque" frame="BODY" unit="LBSFT">
      <function> <property> propulsion/uav/torque-lbsft </property> </function>
      <direction> <x> -1.0 </x> <y> 0.0 </y> <z> 0.0 </z> </direction>
    </moment>
  </external_reactions>

</fdm_config>
