"""The SGT service (issue #13): grasp predictions in over HTTP, simulated outcomes out.

FastAPI app (``app``), SQLite job store (``db``), trial workers (``jobs``), the published view of the
dataset (``dataset``), scene endpoints (``scenes``) and the web page (``page``). Importing this package
loads nothing heavy; ``jacquard serve`` imports the app inside the command.
"""
