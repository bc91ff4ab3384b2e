"""The report over run folders: it reads what runs wrote (metrics, evaluations, predictions) and
writes tables and figures; it never trains or simulates."""
