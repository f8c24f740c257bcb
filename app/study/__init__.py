"""`semg study`: the operator study in simulation (issue 15): generated worlds with goals, a
simulated operator, and the conditions compared on the same worlds and operator seeds."""
