"""Real recordings in (`echo-data import`) and ROS 2 MCAP out (`export-mcap`) of format v1.

sources (what a recording is, by content), mcap_files (our MCAP reader, truncated files too), bags (rosbags:
rosbag2 sqlite3, ROS 1), raw_files (Prophesee / DVSync .raw), aedat4, video (paired .mp4); msgdefs, cdr and ros1
(wire formats); evt3, evt2 and caer (event codecs); event_messages / images / proprio / proprio_file (decoding);
recording (one recording in memory), keysteps (PerAct's rule), importer and exporter (the two commands).
"""
