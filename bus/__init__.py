"""The runtime: node base class (node), transport (transport), graph loading and checking (graph),
supervisor (supervisor), MCAP recorder and reader (record), single-node harness and replay
(harness), the registry of running graphs for tools (registry), and the runtime's own node
types: relay and recorder."""
