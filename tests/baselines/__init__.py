"""The baselines (linear MaxEnt, GPIRL, NPB-FIRL) and the method registry they are entries of."""
