from master_station.station import main

raise SystemExit(main())
