"""Looking at what happened: replayable attempt rows, rerun recordings, videos from a viewer camera.

Nothing here is imported by an evaluation with recording off, except ``attempt_record`` (plain data
the executor writes into each row). rerun and the video writer are imported only when asked for.
"""
