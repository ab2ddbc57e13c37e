"""The closed-loop survey: the vehicle's heading loop flown on a command source, with the
camera, image capture and per-image quality (:mod:`.loop`)."""
