"""Bringing up the fpr node graph: bag recording and replay (rosbag2 with MCAP storage, through the
`rosbags` library) and flight reports (the paper's Fig. 8-10 and Table 3) from any bag."""
