"""Readers of recorded media (stereo image folders, video files: media.recordings) and of live
cameras (media.cameras): below the nodes and tools, above nothing of the project (no motion/, msgs/
or bus/ imports), so a node, a tool and a benchmark read a recording or a camera the same way."""
