"""Diagnostics of a learned safety mask: how it compares with value iteration, how well
its P_safe is calibrated against Monte-Carlo rollouts, and what it allowed before crashes.

Everything here works on in-memory objects (a `PolicyView` and a domain); only
`safecli.report.mask_report` knows the database and the kept policies.
"""
