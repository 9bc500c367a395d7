"""The robot's screen: a web page (served by ``labelbot screen``) that shows the person in front of
the robot what the service sees and wants, and says each prompt aloud. See docs/screen.md."""
