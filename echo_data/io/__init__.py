"""Real-robot recordings: ROS 2 MCAP files in (`import-mcap`) and out (`export-mcap`) of format v1.

msgdefs (ros2msg schema texts), cdr (the wire format), evt3 (Prophesee EVT 3.0 codec), event_messages / images /
proprio (message decoding), mcap_files (reading files, truncated ones too), recording (topic choice, one
recording in memory), keysteps (PerAct's rule), importer and exporter (the two commands).
"""
