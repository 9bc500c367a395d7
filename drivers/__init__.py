"""labelbot drivers: camera, hands, speech, SLAM pose and mobile base, one interface per kind."""
