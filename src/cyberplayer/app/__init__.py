"""The shells over the library: the command line, the live server for play with people
in their browsers, and parameter sweeps on Ray."""
