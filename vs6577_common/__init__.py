"""The bottom layer, which every other package may import and which imports none of them: the
ROS interface as data (topics, message types, the node list) and the CDR wire codec."""
