# The trajectory each robot flies by default (trajectory `default`: the flight graph's, the
# controller's, fpr_feasibility's), by the description's name. A robot not listed flies the
# generic manoeuvre built from its description (fpr_model/manoeuvre.py).
3dsr: table2
