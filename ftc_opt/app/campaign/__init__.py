"""Running fault campaigns (the scenario distribution and the plant are the library's
:mod:`ftc_opt.campaign`).

* :mod:`.episode`: one (scenario, method) episode, never raising, as a JSON-ready record.
* :mod:`.engine`: serial and Ray execution, one atomically written file per episode, resume.
* :mod:`.summary`: survival statistics, tables and figures of a finished campaign.
* :mod:`.detection`: detection delay, isolation accuracy and false alarms of an observer campaign.
"""
