<?xml version="1.0"?>
<!-- aerocarry's MAVLink 2 dialect: common.xml plus the messages of cooperative
     aerial manipulation. Python bindings are generated from this file with
     mavgen on first use (onboard.protocol.mavlink); never edit generated output.
     Message ids 43000-43019 are ours (unused by every dialect pymavlink ships).
     Frames: the world frame W is x forward, y left, z up; q = [x, y, z, roll,
     pitch, yaw, eta1, eta2] as in the paper (m, rad). -->
<mavlink>
  <include>common.xml</include>
  <version>3</version>
  <dialect>43</dialect>
  <enums>
    <enum name="MAV_CMD">
      <entry value="43100" name="MAV_CMD_AEROCARRY_CALIBRATE_HOVER" hasLocation="false" isDestination="false">
        <description>Groundstation to vehicle, before arming: the coming flight is an unloaded calibration hover (thrust scale, servo current offsets); the vehicle flies uncalibrated and reports AEROCARRY_CALIBRATION.</description>
        <param index="1">1: calibrate; 0: cancel.</param>
      </entry>
    </enum>
    <enum name="AEROCARRY_PHASE">
      <description>Where a vehicle or the mission is.</description>
      <entry value="0" name="AEROCARRY_PHASE_PREFLIGHT"><description>Links coming up, not armed.</description></entry>
      <entry value="1" name="AEROCARRY_PHASE_HOVER"><description>Grasped hover, estimating the payload.</description></entry>
      <entry value="2" name="AEROCARRY_PHASE_TRANSPORT"><description>Flying the object trajectory.</description></entry>
      <entry value="3" name="AEROCARRY_PHASE_HOLD"><description>Holding position (failsafe or abort).</description></entry>
      <entry value="4" name="AEROCARRY_PHASE_DONE"><description>Mission finished.</description></entry>
      <entry value="5" name="AEROCARRY_PHASE_LANDING"><description>Descending to land, then landing.</description></entry>
    </enum>
    <enum name="AEROCARRY_FAILSAFE_TRIGGER">
      <description>What set off a failsafe.</description>
      <entry value="1" name="AEROCARRY_FAILSAFE_TRIGGER_RADIO_LOST"><description>No frame on the radio.</description></entry>
      <entry value="2" name="AEROCARRY_FAILSAFE_TRIGGER_SETPOINT_STALE"><description>The trajectory stream is stale.</description></entry>
      <entry value="3" name="AEROCARRY_FAILSAFE_TRIGGER_FC_LINK_LOST"><description>No frame from the flight controller.</description></entry>
      <entry value="4" name="AEROCARRY_FAILSAFE_TRIGGER_FC_LEFT_OFFBOARD"><description>The flight controller left offboard (or disarmed) on its own.</description></entry>
      <entry value="5" name="AEROCARRY_FAILSAFE_TRIGGER_FC_FAILSAFE"><description>The flight controller reports its own failsafe (critical or emergency state).</description></entry>
      <entry value="6" name="AEROCARRY_FAILSAFE_TRIGGER_MOCAP_STALE"><description>No mocap pose.</description></entry>
      <entry value="7" name="AEROCARRY_FAILSAFE_TRIGGER_MOCAP_FROZEN"><description>The same mocap pose repeated.</description></entry>
      <entry value="8" name="AEROCARRY_FAILSAFE_TRIGGER_MOCAP_GLITCH"><description>Too many mocap poses rejected by the state filter's innovation gate.</description></entry>
      <entry value="9" name="AEROCARRY_FAILSAFE_TRIGGER_ARM_LOST"><description>No heartbeat from the arm bridge.</description></entry>
      <entry value="10" name="AEROCARRY_FAILSAFE_TRIGGER_SERVO_OFFLINE"><description>No joint state from the arm bridge.</description></entry>
      <entry value="11" name="AEROCARRY_FAILSAFE_TRIGGER_SERVO_ERROR"><description>A Dynamixel hardware-error bit.</description></entry>
      <entry value="12" name="AEROCARRY_FAILSAFE_TRIGGER_CAN_BUS_OFF"><description>The CAN bus is off (send or receive fails).</description></entry>
      <entry value="13" name="AEROCARRY_FAILSAFE_TRIGGER_CAN_ERROR_STORM"><description>Too many CAN error frames.</description></entry>
      <entry value="14" name="AEROCARRY_FAILSAFE_TRIGGER_PEER_LOST"><description>A vehicle's radio is silent (the groundstation's view).</description></entry>
      <entry value="15" name="AEROCARRY_FAILSAFE_TRIGGER_PEER_FAILSAFE"><description>A vehicle reports a failsafe, hold or landing of its own.</description></entry>
      <entry value="16" name="AEROCARRY_FAILSAFE_TRIGGER_ESTIMATE_DIVERGED"><description>A mass estimate is not finite or outside [0, fleet capacity].</description></entry>
      <entry value="17" name="AEROCARRY_FAILSAFE_TRIGGER_ESTIMATES_DISAGREE"><description>The vehicles' mass estimates disagree beyond a bound.</description></entry>
      <entry value="18" name="AEROCARRY_FAILSAFE_TRIGGER_ENVELOPE_BREACH"><description>The measured end-effector offset is outside the envelope.</description></entry>
      <entry value="19" name="AEROCARRY_FAILSAFE_TRIGGER_OVERRUN_STORM"><description>Too many 1 kHz loop overruns.</description></entry>
      <entry value="20" name="AEROCARRY_FAILSAFE_TRIGGER_FC_OFFBOARD_LOSS"><description>The flight controller's own offboard-loss failsafe (COM_OF_LOSS_T).</description></entry>
    </enum>
    <enum name="AEROCARRY_FAILSAFE_ACTION">
      <description>Failsafe actions, ranked: the most severe active one wins.</description>
      <entry value="0" name="AEROCARRY_FAILSAFE_ACTION_NONE"><description>No action.</description></entry>
      <entry value="1" name="AEROCARRY_FAILSAFE_ACTION_WARN"><description>Report only.</description></entry>
      <entry value="2" name="AEROCARRY_FAILSAFE_ACTION_HOLD"><description>Coordinated hold: every vehicle keeps its place relative to the payload, at rest.</description></entry>
      <entry value="3" name="AEROCARRY_FAILSAFE_ACTION_LAND"><description>Coordinated land: descend together at a set rate, then the flight controller lands.</description></entry>
      <entry value="4" name="AEROCARRY_FAILSAFE_ACTION_FC_LAND"><description>Hand over to the flight controller's own landing.</description></entry>
      <entry value="5" name="AEROCARRY_FAILSAFE_ACTION_DISARM"><description>Disarm (only on the ground or by operator command).</description></entry>
    </enum>
  </enums>
  <messages>
    <message id="43000" name="AEROCARRY_TRAJECTORY">
      <description>Groundstation to vehicle: its desired trajectory q_d, q_d-dot, q_d-ddot (eqs. 36-44), valid at time_usec.</description>
      <field type="uint64_t" name="time_usec" units="us">Groundstation time of the sample.</field>
      <field type="uint8_t" name="target_system">Vehicle system id.</field>
      <field type="uint8_t" name="phase" enum="AEROCARRY_PHASE">Mission phase.</field>
      <field type="float[8]" name="q">Desired q (m, rad).</field>
      <field type="float[8]" name="qdot">Desired q-dot (m/s, rad/s).</field>
      <field type="float[8]" name="qddot">Desired q-ddot (m/s^2, rad/s^2).</field>
    </message>
    <message id="43001" name="AEROCARRY_STATE">
      <description>Vehicle to groundstation: its filtered state and payload mass estimate.</description>
      <field type="uint64_t" name="time_usec" units="us">Vehicle time.</field>
      <field type="uint8_t" name="phase" enum="AEROCARRY_PHASE">Vehicle phase.</field>
      <field type="float[8]" name="q">Filtered q (m, rad).</field>
      <field type="float[8]" name="qdot">Filtered q-dot (m/s, rad/s).</field>
      <field type="float" name="mass_estimate_kg" units="kg">m-hat of eq. (17).</field>
      <extensions/>
      <field type="float" name="local_mass_kg" units="kg">m-hat of eq. (17) without the consensus term (Gamma_2 = 0): the vehicle's own view of the payload, which the groundstation's estimates-disagree row watches.</field>
    </message>
    <message id="43002" name="AEROCARRY_MASS_ESTIMATE">
      <description>Vehicle to groundstation: its mass estimate for its neighbours' consensus (eq. 18); the groundstation passes it on in AEROCARRY_FLEET_ESTIMATE.</description>
      <field type="uint64_t" name="time_usec" units="us">Time of the estimate at its vehicle.</field>
      <field type="uint8_t" name="vehicle_id">System id of the vehicle that made it.</field>
      <field type="float" name="mass_kg" units="kg">Its m-hat.</field>
    </message>
    <message id="43008" name="AEROCARRY_FLEET_ESTIMATE">
      <description>Groundstation to vehicle, every cycle: its consensus neighbours' mass estimates (eq. 18) that came in since the last frame, up to 8 in one frame, so that a vehicle's radio carries one such frame a cycle whatever the fleet's size, and in the same frame the vehicle's own estimate as the groundstation had it (the echo it compares theirs with, so that both sides of the comparison arrive together).</description>
      <field type="uint64_t" name="time_usec" units="us">Groundstation time.</field>
      <field type="uint8_t" name="target_system">Vehicle system id.</field>
      <field type="float" name="own_mass_kg" units="kg">The vehicle's own m-hat as the groundstation last had it (the fleet's mean when it had none).</field>
      <field type="uint8_t" name="count">Entries used (0 to 8).</field>
      <field type="float[8]" name="mass_kg" units="kg">Each neighbour's m-hat.</field>
      <field type="uint8_t[8]" name="vehicle_id">Each neighbour's system id.</field>
    </message>
    <message id="43003" name="AEROCARRY_ENVELOPE">
      <description>Groundstation to vehicle: the flight envelope the consensus mass allows (eqs. 32-35, 41-43).</description>
      <field type="uint64_t" name="time_usec" units="us">Groundstation time.</field>
      <field type="uint8_t" name="target_system">Vehicle system id.</field>
      <field type="float" name="consensus_mass_kg" units="kg">Mean of the fleet's estimates.</field>
      <field type="float" name="mass_kg" units="kg">The payload mass this vehicle's envelope comes from: its own estimate (eq. 43).</field>
      <field type="float" name="x_limit_m" units="m">x-bar_e.</field>
      <field type="float" name="z_limit_m" units="m">z-bar_e.</field>
      <field type="float" name="x_e_m" units="m">Planned end-effector x in the body frame.</field>
      <field type="float" name="z_e_m" units="m">Planned end-effector z in the body frame.</field>
      <field type="float" name="h_x">Activation of the x task (0..1).</field>
      <field type="float" name="h_z">Activation of the z task (0..1).</field>
    </message>
    <message id="43004" name="AEROCARRY_LOOP_HEALTH">
      <description>Vehicle to groundstation: the 1 kHz loop's health.</description>
      <field type="uint64_t" name="time_usec" units="us">Vehicle time.</field>
      <field type="uint32_t" name="loops">Control steps so far.</field>
      <field type="uint32_t" name="overruns">Steps that missed their deadline.</field>
      <field type="float" name="period_p50_us" units="us">Median loop period.</field>
      <field type="float" name="period_p99_us" units="us">99th percentile loop period.</field>
      <field type="float" name="period_max_us" units="us">Longest loop period.</field>
      <field type="uint16_t" name="mocap_age_ms" units="ms">Age of the newest mocap pose.</field>
      <field type="uint16_t" name="setpoint_age_ms" units="ms">Age of the newest trajectory setpoint.</field>
    </message>
    <message id="43005" name="AEROCARRY_VEHICLE_STATUS">
      <description>Vehicle to groundstation (2 Hz): what the pre-flight checks need.</description>
      <field type="uint64_t" name="time_usec" units="us">Vehicle time.</field>
      <field type="uint8_t" name="phase" enum="AEROCARRY_PHASE">Vehicle phase.</field>
      <field type="uint8_t" name="fc_armed">1 when the flight controller reports armed.</field>
      <field type="uint32_t" name="fc_custom_mode">The flight controller's PX4 custom mode.</field>
      <field type="uint16_t" name="fc_age_ms" units="ms">Age of the newest flight-controller frame.</field>
      <field type="uint16_t" name="arm_age_ms" units="ms">Age of the newest arm-bridge heartbeat.</field>
      <field type="uint8_t" name="arm_hardware_error">Dynamixel hardware-error bits of both servos (OR).</field>
      <field type="uint16_t" name="mocap_age_ms" units="ms">Age of the newest mocap pose.</field>
      <field type="uint32_t" name="signing_rejected">Radio frames refused by signing so far.</field>
      <extensions/>
      <field type="uint8_t" name="calibrated">1 when the vehicle flies with a calibration (AEROCARRY_CALIBRATION) loaded.</field>
    </message>
    <message id="43006" name="AEROCARRY_FAILSAFE">
      <description>A failsafe event: a vehicle's (vehicle to groundstation) or the fleet's (groundstation to every vehicle, vehicle_id 0).</description>
      <field type="uint64_t" name="time_usec" units="us">Time of the event at its sender.</field>
      <field type="uint8_t" name="vehicle_id">System id of the vehicle that decided it; 0: the groundstation.</field>
      <field type="uint8_t" name="subject_id">System id of the vehicle the trigger is about; 0: the fleet.</field>
      <field type="uint8_t" name="trigger" enum="AEROCARRY_FAILSAFE_TRIGGER">What set it off.</field>
      <field type="uint8_t" name="action" enum="AEROCARRY_FAILSAFE_ACTION">What is done.</field>
    </message>
    <message id="43007" name="AEROCARRY_CALIBRATION">
      <description>Vehicle to groundstation (1 Hz) during and after a calibration hover: what it has measured of itself.</description>
      <field type="uint64_t" name="time_usec" units="us">Vehicle time.</field>
      <field type="float" name="thrust_scale">Realised thrust over the model's for one command.</field>
      <field type="float" name="thrust_scale_sd">Its standard deviation (1 sigma).</field>
      <field type="float[2]" name="servo_current_offset" units="A">Servo current read at zero torque, per servo.</field>
      <field type="uint32_t" name="samples">Hover samples so far (100 Hz once the hover has settled).</field>
      <field type="uint8_t" name="ready">1 when the calibration has enough samples to be used.</field>
    </message>
  </messages>
</mavlink>
