"""The plan (pipeline stages 5-6): threads as loops with an anchor, the string-driven simulation,
validation against the target, props, contraction schedules, and the pipeline that runs it all."""
