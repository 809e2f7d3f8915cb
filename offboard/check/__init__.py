"""``offboard check``: everything that can be known about a vehicle and its link before arming, in one report.

:mod:`offboard.check.report` (the lines and their verdicts), :mod:`offboard.check.probe` (what is listened to on
the link), :mod:`offboard.check.rules` (the verdict of each line from what was measured), :mod:`offboard.check.run`
(the run: connect, request, read, measure; nothing armed or commanded). The command is :mod:`offboard.cli.check`.
"""
