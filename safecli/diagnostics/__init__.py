"""Diagnostics of a learned safety mask: how it compares with value iteration, how well
its P_safe is calibrated against Monte-Carlo rollouts, and what it allowed before crashes.

Everything here works on in-memory objects (a `PolicyView` and a domain) except `cells`,
which loads a database's kept policies and diagnoses them cell by cell; the report
(`safecli.report.mask_report`) only renders what `cells` measured.
"""
