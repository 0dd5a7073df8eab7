<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS participant profile: notice a killed node within about a second.

  A node killed with SIGKILL (or a crash, or a pulled cable) never says goodbye; its peers
  drop it when its participant lease runs out. Fast DDS's default lease is 20 s, so for 20 s
  the generator still counts the dead simulator as a cable_setpoints subscriber (measured
  here: the 'cable_setpoints lost its subscriber' WARN came 20.8 s after the kill) and a
  long-lived client still sees the dead generator's services. With this profile: 1 s lease,
  announced every 0.25 s (measured: WARN 1.0 s after the kill).

  The lease is announced by the participant that may die, so every node process of the
  robot needs the profile:
    export FASTRTPS_DEFAULT_PROFILES_FILE=<share>/cspr_dynamic_traj/config/fastdds_short_lease.xml
  It changes nothing else (transports and the ROS_AUTOMATIC_DISCOVERY_RANGE handling stay
  rmw_fastrtps's). Cost: four small announcements a second per process; a process stalled
  for more than 1 s is dropped by its peers and rediscovered when it runs again. See
  msg_docs/deployment.md.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="cspr_short_lease" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseDuration>
            <sec>1</sec>
            <nanosec>0</nanosec>
          </leaseDuration>
          <leaseAnnouncement>
            <sec>0</sec>
            <nanosec>250000000</nanosec>
          </leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
