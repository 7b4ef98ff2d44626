"""The logs delaytrack reads and writes, with no DDS: rosbag2 MCAP files
(:mod:`delaytrack.logs.bag`, the ROS 2 message definitions they carry in
:mod:`delaytrack.logs.msgdefs`), the node's older JSON flight logs
(:mod:`delaytrack.logs.log`), the MCAP record walker both read with
(:mod:`delaytrack.logs.walker`), one run from any of them as arrays
(:mod:`delaytrack.logs.logdata`) and its figures
(:mod:`delaytrack.logs.logplot`).

The messages are the classes of :mod:`delaytrack.ros.msgs` (their CDR
layout); reading or writing a log opens no DDS participant.
"""
