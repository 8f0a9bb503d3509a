"""Tables, figures and the cross-simulator report, all computed from run outputs."""
