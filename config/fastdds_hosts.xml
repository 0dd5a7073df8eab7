<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS participant profile for the split deployment (planner, drive, logger hosts):
  UDPv4 only, the 1 s lease of fastdds_short_lease.xml, a 50 ms writer heartbeat.

  UDPv4 only: Fast DDS's built-in transports are shared memory plus UDPv4, and it sends
  through shared memory to every participant it takes for one on the same host (same
  machine id, same /dev/shm). Hosts that share a kernel (the test hosts of
  test/nethosts.py, network namespaces; containers sharing /dev/shm) would then exchange
  the data past the network, and a cut link would cut nothing. On separate machines the
  profile changes nothing on the wire (they never share memory); processes of one machine
  then talk over UDP on the loopback instead of shared memory, which also avoids the
  shared-memory stall after a SIGKILL of reliability.md (eProsima/Fast-DDS #5053).

  1 s lease announced every 0.25 s: a host that is gone (power, cable, SIGKILL) is dropped
  by its peers within about a second instead of Fast DDS's default 20 s.

  Writers' heartbeat every 50 ms (Fast DDS's default is 3 s): a reliable reader delivers in
  order, so after a link outage the samples that follow a lost one wait until the writer's
  heartbeat lets the reader ask for it again. Measured on the test hosts, cuts of 0.3 s:
  the first fresh cable_trajectory reached the drive 0.05-0.16 s (median 0.12 s, 10 cuts)
  after the link was back with the default, 0.02-0.16 s (median 0.04 s, 12 cuts) with
  50 ms; a trajectory's horizon leaves 0.15-0.2 s after a 0.3 s cut.

  Discovery is left to rmw_fastrtps: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST plus
  ROS_STATIC_PEERS (the other hosts' addresses) gives unicast discovery of exactly those
  hosts. See msg_docs/deployment.md, section 2.

    export FASTRTPS_DEFAULT_PROFILES_FILE=<share>/cspr_dynamic_traj/config/fastdds_hosts.xml
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>cspr_udpv4</transport_id>
      <type>UDPv4</type>
      <!-- 4 MiB (the kernel caps it at net.core.rmem_max / wmem_max): a busy receiver's
           socket buffer fills in a stall, and a datagram dropped there can be repaired only
           while the writer's history (depth 10: 20 ms at 500 Hz) still holds it. -->
      <sendBufferSize>4194304</sendBufferSize>
      <receiveBufferSize>4194304</receiveBufferSize>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="cspr_hosts" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>cspr_udpv4</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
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
  <data_writer profile_name="cspr_hosts_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>50000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
