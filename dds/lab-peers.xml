<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS for the node's PC with multicast off: discovery by unicast
     to the robot (docs/quickstart-turtlebot3.md). Put the PC's interface in
     place of wlan0 and the robot's address in place of 192.168.1.20; add a
     Peer for every other machine (the motion-capture PC). -->
<CycloneDDS>
  <Domain id="any">
    <General>
      <Interfaces>
        <NetworkInterface name="wlan0"/>
      </Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>32</MaxAutoParticipantIndex>
      <Peers>
        <Peer address="192.168.1.20"/>
      </Peers>
    </Discovery>
  </Domain>
</CycloneDDS>
