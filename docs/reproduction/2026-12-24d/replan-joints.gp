set terminal pngcairo size 1100,700
set output 'replan-joints.png'
set title 'dse-replan, SMotion, one episode: the 7 joints [rad] over the executed waypoints (a replan every 4)'
set xlabel 'waypoint'
set ylabel 'rad'
set key outside bottom center horizontal
set xtics 4
set grid xtics
plot 'replan-joints.dat' u 1:2 w l lc rgb '#d62728' t 'q alone', \
  'replan-joints.dat' u 1:9 w l lw 2 lc rgb '#1f77b4' t 'plans on the executed path', \
  'replan-joints.dat' u 1:16 w l dt 2 lc rgb 'black' t 'the demo from that start', \
  'replan-joints.dat' u 1:3 w l lc rgb '#d62728' t '', \
  'replan-joints.dat' u 1:10 w l lw 2 lc rgb '#1f77b4' t '', \
  'replan-joints.dat' u 1:17 w l dt 2 lc rgb 'black' t '', \
  'replan-joints.dat' u 1:4 w l lc rgb '#d62728' t '', \
  'replan-joints.dat' u 1:11 w l lw 2 lc rgb '#1f77b4' t '', \
  'replan-joints.dat' u 1:18 w l dt 2 lc rgb 'black' t '', \
  'replan-joints.dat' u 1:5 w l lc rgb '#d62728' t '', \
  'replan-joints.dat' u 1:12 w l lw 2 lc rgb '#1f77b4' t '', \
  'replan-joints.dat' u 1:19 w l dt 2 lc rgb 'black' t '', \
  'replan-joints.dat' u 1:6 w l lc rgb '#d62728' t '', \
  'replan-joints.dat' u 1:13 w l lw 2 lc rgb '#1f77b4' t '', \
  'replan-joints.dat' u 1:20 w l dt 2 lc rgb 'black' t '', \
  'replan-joints.dat' u 1:7 w l lc rgb '#d62728' t '', \
  'replan-joints.dat' u 1:14 w l lw 2 lc rgb '#1f77b4' t '', \
  'replan-joints.dat' u 1:21 w l dt 2 lc rgb 'black' t '', \
  'replan-joints.dat' u 1:8 w l lc rgb '#d62728' t '', \
  'replan-joints.dat' u 1:15 w l lw 2 lc rgb '#1f77b4' t '', \
  'replan-joints.dat' u 1:22 w l dt 2 lc rgb 'black' t ''
