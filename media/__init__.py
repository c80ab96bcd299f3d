"""Readers of recorded media (stereo image folders, video files): below the nodes and tools, above
nothing of the project (no motion/, msgs/ or bus/ imports), so a node, a tool and a benchmark read
a recording the same way."""
