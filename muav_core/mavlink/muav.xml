<?xml version="1.0"?>
<!--
  muav: the MAVLink dialect of cooperative bistatic-radar tracking by a team of fixed-wing MUAVs.

  It includes ardupilotmega.xml (ArduPlane's custom modes, MAV_CMD_GUIDED_CHANGE_HEADING from
  common.xml) and adds two private messages in the unallocated id range 61000+
  (docs/conventions.md, "MAVLink"):

  * MUAV_RADAR_MEASUREMENT (61000), aircraft -> ground station: one detection of a receiver's
    scan per message, scan_size messages per radar epoch (one message, scan_size 0, for an
    empty scan).
  * MUAV_STEP (61001), ground station -> aircraft, the lockstep handshake.

  Units are physical and every value that the tracker uses bit for bit is a double.
  Change a field and the CRC_EXTRA changes: both ends must be rebuilt from this file. Fields after
  <extensions/> are outside the CRC_EXTRA: a frame without them (an older sender, an older tlog)
  decodes with them zero, which is why MUAV_RADAR_FLAG_SCAN says when the scan fields are valid.
-->
<mavlink>
  <include>ardupilotmega.xml</include>
  <enums>
    <enum name="MUAV_RADAR_FLAGS" bitmask="true">
      <description>Bits of MUAV_RADAR_MEASUREMENT.flags.</description>
      <entry value="1" name="MUAV_RADAR_FLAG_SIMULATED">
        <description>Synthesised from a simulated truth target (emulated fleet), not a real receiver.</description>
      </entry>
      <entry value="2" name="MUAV_RADAR_FLAG_RX_POSITION_VALID">
        <description>rx_north/rx_east/rx_down and lat/lon/alt are valid.</description>
      </entry>
      <entry value="4" name="MUAV_RADAR_FLAG_RX_VELOCITY_VALID">
        <description>rx_vn/rx_ve/rx_vd are valid.</description>
      </entry>
      <entry value="8" name="MUAV_RADAR_FLAG_LOCKSTEP">
        <description>Sent by a world in lockstep: the sender waits for MUAV_STEP with this time_usec.</description>
      </entry>
      <entry value="16" name="MUAV_RADAR_FLAG_SCAN">
        <description>scan_size and scan_index are valid. Without this bit (a sender that predates
          the extension fields) the message is a scan of one detection: scan_size 1, scan_index 0.</description>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="61000" name="MUAV_RADAR_MEASUREMENT">
      <description>One bistatic delay/Doppler measurement of one target by the receiver aboard the
        sending aircraft (the receiver id is the sender's system id). Self-contained: the receiver's
        position and ground velocity at the time of validity travel with it. Doppler follows
        f_D = -(f_c / c) * d(R_b + R_i)/dt; delay tau = (R_b + R_i) / c, c = 299792458 m/s.
        A receiver's epoch is a scan of zero, one or several detections: scan_size messages with the
        same time_usec and scan_index 0 .. scan_size - 1, each a detection (the target's or a false
        alarm, the receiver cannot tell). An empty scan (no detection: a missed detection) is one
        message with scan_size 0, scan_index 0 and delay and doppler NaN; its receiver position,
        velocity and noise fields are valid as in any other. A ground station that holds all
        scan_size detections (or the empty scan) of a receiver's epoch has its whole scan, so a
        missing message is a lost packet, not a missed detection.</description>
      <field type="uint64_t" name="time_usec" units="us">Time of validity on the vehicle clock (0 at the start of the run; t_k = k * dt).</field>
      <field type="double" name="delay" units="s">Bistatic delay tau = (R_b + R_i) / c.</field>
      <field type="double" name="doppler" units="Hz">Bistatic Doppler shift f_D.</field>
      <field type="double" name="carrier_freq" units="Hz">Carrier frequency f_c of the transmitter.</field>
      <field type="double" name="delay_std" units="s">Standard deviation of the delay noise.</field>
      <field type="double" name="doppler_std" units="Hz">Standard deviation of the Doppler noise.</field>
      <field type="double" name="rx_north" units="m">Receiver position at time_usec, local NED north of the base (transmitter).</field>
      <field type="double" name="rx_east" units="m">Receiver position at time_usec, local NED east.</field>
      <field type="double" name="rx_down" units="m">Receiver position at time_usec, local NED down.</field>
      <field type="double" name="rx_vn" units="m/s">Receiver ground velocity at time_usec, north.</field>
      <field type="double" name="rx_ve" units="m/s">Receiver ground velocity at time_usec, east.</field>
      <field type="double" name="rx_vd" units="m/s">Receiver ground velocity at time_usec, down.</field>
      <field type="int32_t" name="lat" units="degE7">Receiver latitude at time_usec (WGS-84).</field>
      <field type="int32_t" name="lon" units="degE7">Receiver longitude at time_usec (WGS-84).</field>
      <field type="int32_t" name="alt" units="mm">Receiver altitude at time_usec (above the WGS-84 ellipsoid).</field>
      <field type="uint16_t" name="flags" enum="MUAV_RADAR_FLAGS" display="bitmask">Flags.</field>
      <field type="uint8_t" name="target_id">Which target this measures (0 for the paper's single target).</field>
      <extensions/>
      <field type="uint8_t" name="scan_size">Detections in this receiver's scan at time_usec (0: an empty scan). Valid with MUAV_RADAR_FLAG_SCAN.</field>
      <field type="uint8_t" name="scan_index">This detection's position in the scan, 0 .. scan_size - 1 (0 in an empty scan). Valid with MUAV_RADAR_FLAG_SCAN.</field>
    </message>
    <message id="61001" name="MUAV_STEP">
      <description>Lockstep handshake, ground station -> aircraft. Sent to each aircraft after the
        heading command(s) the ground station decided for the step that starts at time_usec (the
        time_usec of that step's radar measurements). It means: "I am done with step time_usec; fly
        my latest command over [time_usec, time_usec + dt]". A world in lockstep advances only
        when every live aircraft has received MUAV_STEP with time_usec at or beyond the current
        step (or a timeout expires). Commands that arrive after it apply from the next step. It
        also counts as a ground-station heartbeat for the failsafe. Aircraft in realtime ignore it.</description>
      <field type="uint64_t" name="time_usec" units="us">time_usec of the step being released (vehicle clock).</field>
      <field type="uint8_t" name="target_system">System ID of the aircraft.</field>
      <field type="uint8_t" name="target_component">Component ID (1, or 0 for any).</field>
      <field type="uint8_t" name="n_commands">How many commands the ground station sent this aircraft for this step (diagnostic).</field>
    </message>
  </messages>
</mavlink>
