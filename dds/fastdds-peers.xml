<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS on the robot (a Turtlebot3 on Humble or Jazzy, rmw_fastrtps) with
     multicast off: discovery by unicast to the node's PC
     (docs/quickstart-turtlebot3.md). Put the PC's address in place of
     192.168.1.10. Humble: export FASTRTPS_DEFAULT_PROFILES_FILE=<this file>;
     Jazzy: FASTDDS_DEFAULT_PROFILES_FILE. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="delaytrack_peers" is_default_profile="true">
    <rtps>
      <builtin>
        <initialPeersList>
          <locator>
            <udpv4>
              <address>192.168.1.10</address>
            </udpv4>
          </locator>
        </initialPeersList>
      </builtin>
    </rtps>
  </participant>
</profiles>
