"""fpr_viz: /tf, markers and the report video of a flying parallel robot."""
