"""Assistance: intent estimation and the control modes PT, VA, SA-LB and SA-CBF."""
