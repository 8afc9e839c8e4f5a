from slave_station.station import main

raise SystemExit(main())
