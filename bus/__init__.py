"""The runtime: node base class, transport, graph loading and checking, supervisor, recorder and replay."""
