// Quarter of an annulus a = 1 <= r <= b = 2 mm in x >= 0, y >= 0 (a 2D body: geometry.dimension = 2),
// with facet physical groups on its four edges (tests/test_plane.py, plane-strain Lame).
a = 1.0; b = 2.0; h = 0.1;
Point(1) = {0, 0, 0, h};
Point(2) = {a, 0, 0, h}; Point(3) = {b, 0, 0, h};
Point(4) = {0, b, 0, h}; Point(5) = {0, a, 0, h};
Line(1) = {2, 3};
Circle(2) = {3, 1, 4};
Line(3) = {4, 5};
Circle(4) = {5, 1, 2};
Curve Loop(1) = {1, 2, 3, 4};
Plane Surface(1) = {1};
Physical Curve("bottom") = {1};
Physical Curve("outer") = {2};
Physical Curve("left") = {3};
Physical Curve("inner") = {4};
Physical Surface("body") = {1};
