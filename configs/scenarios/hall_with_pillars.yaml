# The custom-scenario example of issue #3 (world frame, metres, radians), made feasible: in the
# issue's text the circle stands on the person's path (y = 0), the last waypoint lies on the
# wall at y = 2 and the pedestrian walks through that wall. Here the circle is at y = 0.75
# (its edge 0.4 m from the path), the walk ends at y = 1.4 and the pedestrian turns at y = 1.5.
# Load it with follow_env.scenarios.load_scenario or gym.make(id, scenario="<this file>").
version: 1
name: hall_with_pillars
duration: 40.0
robot: {pose: [0.0, 0.0, 0.0]}            # x, y, yaw
person: {waypoints: [[1.5, 0.0], [6.0, 0.0], [9.0, 1.4]], speed: 1.0, height: 1.6}
obstacles:
  - {type: circle, center: [3.0, 0.75], radius: 0.35}
  - {type: box, center: [5.0, -1.0], size: [1.0, 0.6], angle: 0.0}
  - {type: wall, start: [0.0, 2.0], end: [10.0, 2.0], thickness: 0.1}
  - {type: pedestrian, waypoints: [[7.0, -3.0], [7.0, 1.5]], speed: 0.8, radius: 0.25}
