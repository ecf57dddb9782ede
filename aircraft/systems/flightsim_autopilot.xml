<?xml version="1.0"?>
<!--
  flightsim autopilot: holds the three setpoints of the motion model of
  Prevost et al. (2008), Fig. 1 - horizontal speed r_s (held as true airspeed in calm
  air, as horizontal ground speed in weather),
  horizontal course over ground r_theta and altitude r_z - by successive loop
  closure (Beard and McLain 2012, ch. 6):

    speed     throttle = trim + PI(v_sp - v_t)                      (calm air)
                       = trim + PI(clip(v_sp - v_g, v_min - v_t, v_max - v_t))  (in weather)
    altitude  hdot_cmd = clip(k_h (h_sp - h), -sink, climb)
              theta_cmd = trim + PI(hdot_cmd - hdot) + turn feed-forward, clipped
              elevator  = trim - PI(theta_cmd - theta) + k_q q
    course    chidot_cmd = clip(PI(wrap(chi_sp - chi)), +/-turn rate)
              phi_cmd  = shaped, rate-limited clip(atan(V chidot_cmd / g), +/-bank)
                         (V = V_t in calm air; V_g / cos(chi - psi) in a wind)
              aileron  = trim + k_phi (phi_cmd - phi) + k_p (phidot_cmd - p)
    yaw       rudder   = trim + k_beta beta - k_r washout(r)

  The system works in JSBSim's own units (ft, ft/s, rad) because it reads
  JSBSim's properties directly; flightsim.units converts at the Python edge.
  Every gain and limit is a property under ap/gain/ or ap/limit/, declared here
  with placeholder values and overwritten at start-up from the airframe's
  autopilot.toml, so one system file serves every airframe.

  Rates: the outer loops (speed, altitude, course) run every 4th FDM step (30 Hz
  at the default 120 Hz), as on a real autopilot; the inner pitch, roll and yaw
  loops and the bank-command shaping run at the full FDM rate. The inner loops'
  surface commands (elevator, aileron, rudder) are formed in the last channel,
  "Engage", which writes them to the airframe's FCS while engaged.

  Integrators: the PI components are held (trigger = 1) while their output sits
  on a limit and the error pushes further (conditional integration), and are
  zeroed (trigger = -1) while the autopilot is disengaged, e.g. during trim.
-->
<system name="flightsim_autopilot">

  <property value="0"> ap/engaged </property>
  <!-- The trigger of the integrators held only while disengaged (ap/pitch-pi,
       ap/bank-cmd-rad): -1 while disengaged, 0 engaged. Written together with
       ap/engaged by the vehicle (Vehicle.reset), so no component evaluates it
       every step. -->
  <property value="-1"> ap/reset-hold </property>
  <property value="0"> ap/setpoint/vt-fps </property>
  <property value="0"> ap/setpoint/course-rad </property>
  <property value="0"> ap/setpoint/h-sl-ft </property>
  <property value="0"> ap/wind-turn </property>  <!-- 1: turn coordination on the ground course (in wind) -->
  <property value="0"> ap/ground-speed </property>  <!-- 1: hold the horizontal ground speed (in wind) -->
  <property value="0"> ap/limit/airspeed-min-fps </property>
  <property value="0"> ap/limit/airspeed-max-fps </property>

  <property value="0"> ap/trim/throttle </property>
  <property value="0"> ap/trim/elevator </property>
  <property value="0"> ap/trim/aileron </property>
  <property value="0"> ap/trim/rudder </property>
  <property value="0"> ap/trim/theta-rad </property>

  <property value="0"> ap/gain/speed-kp </property>
  <property value="0"> ap/gain/speed-ki </property>
  <property value="0"> ap/gain/altitude-kp </property>
  <property value="0"> ap/limit/climb-fps </property>
  <property value="0"> ap/limit/sink-fps </property>
  <property value="0"> ap/gain/climb-kp </property>
  <property value="0"> ap/gain/climb-ki </property>
  <property value="0"> ap/gain/turn-pitch-ff </property>
  <property value="0"> ap/limit/pitch-up-rad </property>
  <property value="0"> ap/limit/pitch-down-rad </property>
  <property value="0"> ap/gain/pitch-kp </property>
  <property value="0"> ap/gain/pitch-ki </property>
  <property value="0"> ap/gain/pitch-kq </property>
  <property value="0"> ap/gain/course-kp </property>
  <property value="0"> ap/gain/course-ki </property>
  <property value="0"> ap/limit/bank-rad </property>
  <property value="0"> ap/limit/turn-rate-rps </property>
  <property value="0"> ap/limit/bank-rate-rps </property>
  <property value="0"> ap/gain/roll-kp </property>
  <property value="0"> ap/gain/roll-kd </property>
  <property value="0"> ap/gain/yaw-kbeta </property>
  <property value="0"> ap/gain/yaw-kr </property>

  <!-- A PI is held at a limit when the error would push it further, and zeroed
       while disengaged. -->
  <channel name="Speed" execrate="4">
    <!-- The plan is made in the ground frame (eq. 11 moves the object by its ground
         velocity), so in a wind the loop holds what the plan predicts: the horizontal
         ground speed, as the course loop holds the ground course. A wind or the slow
         part of a gust along the track is then rejected by the loop instead of being
         left to the TCU's disturbance observer (issue 11: with the airspeed held, moderate
         turbulence moves the UAV 30-40 m along its track in 20 s, most of the plan's
         error). The error is clipped so that the airspeed the loop asks for stays within
         the airframe's envelope (a tailwind never slows it towards the stall, a headwind
         never drives it past its top speed); there the airspeed is held and the rest is
         the observer's. Unset (calm air), this is exactly the airspeed hold, and in calm
         level flight the two are the same loop, so the identified G(z) holds for both. -->
    <fcs_function name="ap/speed-error-fps">
      <function>
        <ifthen>
          <gt> <property> ap/ground-speed </property> <value> 0.5 </value> </gt>
          <max>
            <difference> <property> ap/limit/airspeed-min-fps </property> <property> velocities/vt-fps </property> </difference>
            <min>
              <difference> <property> ap/limit/airspeed-max-fps </property> <property> velocities/vt-fps </property> </difference>
              <difference> <property> ap/setpoint/vt-fps </property> <property> velocities/vg-fps </property> </difference>
            </min>
          </max>
          <difference> <property> ap/setpoint/vt-fps </property> <property> velocities/vt-fps </property> </difference>
        </ifthen>
      </function>
    </fcs_function>
    <fcs_function name="ap/speed-hold">
      <function>
        <ifthen>
          <lt> <property> ap/engaged </property> <value> 0.5 </value> </lt>
          <value> -1 </value>
          <or>
            <and> <ge> <property> ap/throttle-cmd </property> <value> 0.999 </value> </ge>
                  <gt> <property> ap/speed-error-fps </property> <value> 0 </value> </gt> </and>
            <and> <le> <property> ap/throttle-cmd </property> <value> 0.001 </value> </le>
                  <lt> <property> ap/speed-error-fps </property> <value> 0 </value> </lt> </and>
          </or>
        </ifthen>
      </function>
    </fcs_function>
    <pid name="ap/speed-pi">
      <input> ap/speed-error-fps </input>
      <kp> ap/gain/speed-kp </kp>
      <ki> ap/gain/speed-ki </ki>
      <trigger> ap/speed-hold </trigger>
    </pid>
    <fcs_function name="ap/throttle-cmd">
      <function>
        <sum> <property> ap/trim/throttle </property> <property> ap/speed-pi </property> </sum>
      </function>
      <clipto> <min> 0.0 </min> <max> 1.0 </max> </clipto>
    </fcs_function>
  </channel>

  <channel name="Altitude" execrate="4">
    <fcs_function name="ap/climb-cmd-fps">
      <function>
        <product> <property> ap/gain/altitude-kp </property>
          <difference> <property> ap/setpoint/h-sl-ft </property> <property> position/h-sl-ft </property> </difference>
        </product>
      </function>
      <clipto> <min> -ap/limit/sink-fps </min> <max> ap/limit/climb-fps </max> </clipto>
    </fcs_function>
    <fcs_function name="ap/climb-error-fps">
      <function>
        <difference> <property> ap/climb-cmd-fps </property> <property> velocities/h-dot-fps </property> </difference>
      </function>
    </fcs_function>
    <fcs_function name="ap/climb-hold">
      <function>
        <ifthen>
          <lt> <property> ap/engaged </property> <value> 0.5 </value> </lt>
          <value> -1 </value>
          <or>
            <and> <ge> <property> ap/pitch-cmd-rad </property> <property> ap/limit/pitch-up-rad </property> </ge>
                  <gt> <property> ap/climb-error-fps </property> <value> 0 </value> </gt> </and>
            <and> <le> <property> ap/pitch-cmd-rad </property> <property> -ap/limit/pitch-down-rad </property> </le>
                  <lt> <property> ap/climb-error-fps </property> <value> 0 </value> </lt> </and>
          </or>
        </ifthen>
      </function>
    </fcs_function>
    <pid name="ap/climb-pi">
      <input> ap/climb-error-fps </input>
      <kp> ap/gain/climb-kp </kp>
      <ki> ap/gain/climb-ki </ki>
      <trigger> ap/climb-hold </trigger>
    </pid>
    <!-- In a bank the wing must carry 1/cos(phi) g: feed the extra pitch forward
         instead of waiting for the climb-rate integrator. -->
    <fcs_function name="ap/pitch-cmd-rad">
      <function>
        <sum>
          <property> ap/trim/theta-rad </property>
          <property> ap/climb-pi </property>
          <product> <property> ap/gain/turn-pitch-ff </property>
            <difference>
              <quotient> <value> 1.0 </value> <cos> <property> attitude/phi-rad </property> </cos> </quotient>
              <value> 1.0 </value>
            </difference>
          </product>
        </sum>
      </function>
      <clipto> <min> -ap/limit/pitch-down-rad </min> <max> ap/limit/pitch-up-rad </max> </clipto>
    </fcs_function>
  </channel>

  <channel name="Pitch">
    <fcs_function name="ap/pitch-error-rad">
      <function>
        <difference> <property> ap/pitch-cmd-rad </property> <property> attitude/theta-rad </property> </difference>
      </function>
    </fcs_function>
    <pid name="ap/pitch-pi">
      <input> ap/pitch-error-rad </input>
      <kp> ap/gain/pitch-kp </kp>
      <ki> ap/gain/pitch-ki </ki>
      <trigger> ap/reset-hold </trigger>
    </pid>
  </channel>

  <channel name="Course" execrate="4">
    <fcs_function name="ap/course-rad">
      <function>
        <atan2> <property> velocities/v-east-fps </property> <property> velocities/v-north-fps </property> </atan2>
      </function>
    </fcs_function>
    <!-- Wrapped to (-pi, pi]: a step from 170 to -170 deg turns 20 deg. -->
    <fcs_function name="ap/course-error-rad">
      <function>
        <atan2>
          <sin> <difference> <property> ap/setpoint/course-rad </property> <property> ap/course-rad </property> </difference> </sin>
          <cos> <difference> <property> ap/setpoint/course-rad </property> <property> ap/course-rad </property> </difference> </cos>
        </atan2>
      </function>
    </fcs_function>
    <!-- Course error -> turn-rate command -> coordinated bank atan(V chidot / g).
         Commanding the turn rate rather than the bank makes the closed course loop
         the same at every airspeed, so one linear G(z) holds over the envelope. -->
    <fcs_function name="ap/course-hold">
      <function>
        <ifthen>
          <lt> <property> ap/engaged </property> <value> 0.5 </value> </lt>
          <value> -1 </value>
          <or>
            <ge> <abs> <property> ap/turn-rate-cmd-raw-rps </property> </abs> <property> ap/limit/turn-rate-rps </property> </ge>
            <ge> <abs> <property> ap/bank-cmd-raw-rad </property> </abs> <property> ap/limit/bank-rad </property> </ge>
          </or>
        </ifthen>
      </function>
    </fcs_function>
    <pid name="ap/course-pi">
      <input> ap/course-error-rad </input>
      <kp> ap/gain/course-kp </kp>
      <ki> ap/gain/course-ki </ki>
      <trigger> ap/course-hold </trigger>
    </pid>
    <fcs_function name="ap/turn-rate-cmd-raw-rps">
      <function> <property> ap/course-pi </property> </function>
      <clipto> <min> -ap/limit/turn-rate-rps </min> <max> ap/limit/turn-rate-rps </max> </clipto>
    </fcs_function>
    <!-- In a wind the ground course turns at chidot = g tan(phi) cos(chi - psi) / V_g
         (Beard and McLain 2012, eq. 9.14), not at g tan(phi) / V_a: with ap/wind-turn
         set (the vehicle sets it when it flies in weather) the bank uses the ground
         speed and the crab, so the course loop answers as in calm air in any wind.
         Unset (calm air), this is exactly the calm-air bank command. -->
    <fcs_function name="ap/bank-cmd-raw-rad">
      <function>
        <atan>
          <quotient>
            <product>
              <ifthen>
                <gt> <property> ap/wind-turn </property> <value> 0.5 </value> </gt>
                <quotient>
                  <property> velocities/vg-fps </property>
                  <max> <value> 0.5 </value>
                    <cos> <difference> <property> ap/course-rad </property> <property> attitude/psi-rad </property> </difference> </cos>
                  </max>
                </quotient>
                <property> velocities/vt-fps </property>
              </ifthen>
              <property> ap/turn-rate-cmd-raw-rps </property>
            </product>
            <value> 32.174 </value>
          </quotient>
        </atan>
      </function>
      <clipto> <min> -ap/limit/bank-rad </min> <max> ap/limit/bank-rad </max> </clipto>
    </fcs_function>
  </channel>

  <channel name="Roll and yaw">
    <!-- Bank command shaping: a first-order approach (2 1/s) to the clipped command,
         rate-limited. Its rate is known exactly and is fed forward to the roll
         loop, so the roll follows the command without the lag-then-overshoot a
         derivative on measured roll rate alone gives. -->
    <fcs_function name="ap/bank-rate-cmd-rps">
      <function>
        <product> <value> 2.0 </value>
          <difference> <property> ap/bank-cmd-raw-rad </property> <property> ap/bank-cmd-rad </property> </difference>
        </product>
      </function>
      <clipto> <min> -ap/limit/bank-rate-rps </min> <max> ap/limit/bank-rate-rps </max> </clipto>
    </fcs_function>
    <pid name="ap/bank-cmd-rad">  <!-- an integrator that the disengaged autopilot zeroes -->
      <input> ap/bank-rate-cmd-rps </input>
      <kp> 0.0 </kp>
      <ki> 1.0 </ki>
      <trigger> ap/reset-hold </trigger>
    </pid>
    <washout_filter name="ap/yaw-rate-washout">
      <input> velocities/r-rad_sec </input>
      <c1> 1.0 </c1>
    </washout_filter>
  </channel>

  <!-- Commands reach the airframe's own FCS only while engaged: this channel runs
       only while ap/engaged is non-zero (the vehicle writes 0 or 1), and is the
       only writer of the fcs/*-cmd-norm commands; disengaged, each command property
       keeps what trim or the user wrote into it. The surface commands are computed
       here, after every loop of the step, from the values those loops computed in
       it; nothing else reads them. The throttle command is copied every step from
       the speed loop's ap/throttle-cmd (its last 30 Hz value). Stateless components
       only: a channel skipped while disengaged (as in trim) must hold no state that
       the trim's run_ic calls would otherwise advance. -->
  <channel name="Engage" execute="ap/engaged">
    <fcs_function name="ap/engage-throttle">
      <function> <property> ap/throttle-cmd </property> </function>
      <output> fcs/throttle-cmd-norm </output>
    </fcs_function>
    <fcs_function name="ap/elevator-cmd">
      <function>
        <sum>
          <property> ap/trim/elevator </property>
          <property> -ap/pitch-pi </property>
          <product> <property> ap/gain/pitch-kq </property> <property> velocities/q-rad_sec </property> </product>
        </sum>
      </function>
      <clipto> <min> -1.0 </min> <max> 1.0 </max> </clipto>
      <output> fcs/elevator-cmd-norm </output>
    </fcs_function>
    <fcs_function name="ap/aileron-cmd">
      <function>
        <sum>
          <property> ap/trim/aileron </property>
          <product> <property> ap/gain/roll-kp </property>
            <difference> <property> ap/bank-cmd-rad </property> <property> attitude/phi-rad </property> </difference>
          </product>
          <product> <property> ap/gain/roll-kd </property>
            <difference> <property> ap/bank-rate-cmd-rps </property> <property> velocities/p-rad_sec </property> </difference>
          </product>
        </sum>
      </function>
      <clipto> <min> -1.0 </min> <max> 1.0 </max> </clipto>
      <output> fcs/aileron-cmd-norm </output>
    </fcs_function>
    <fcs_function name="ap/rudder-cmd">
      <function>
        <sum>
          <property> ap/trim/rudder </property>
          <product> <property> ap/gain/yaw-kbeta </property> <property> aero/beta-rad </property> </product>
          <product> <property> -ap/gain/yaw-kr </property> <property> ap/yaw-rate-washout </property> </product>
        </sum>
      </function>
      <clipto> <min> -1.0 </min> <max> 1.0 </max> </clipto>
      <output> fcs/rudder-cmd-norm </output>
    </fcs_function>
  </channel>
</system>
